<!-- A training run as five processes over DDS: plant, controller, evaluator, optimizer, recorder.
     The launch ends when the optimizer has spent its budget (on_exit="shutdown"); then
     `furuta report $(var out)` writes the Pareto set and front, the plot and the summary.
       furuta launch launch_scripts/train.launch.xml out:=runs/lab1 [method:=mobo-dm robustness:=delay]
       furuta launch launch_scripts/train.launch.xml out:=runs/lab1 resume:=true bag:=runs/lab1/bag_2
     With ROS 2 and the furuta_mobo package installed: ros2 launch launch_scripts/train.launch.xml out:=... -->
<launch>
  <arg name="out" description="run directory: checkpoint after every evaluation"/>
  <arg name="method" default="mobo-gm" description="mobo-gm, mobo-dm, mobo-ugm or scalar-bo"/>
  <arg name="robustness" default="gain" description="the evaluator's margin, matching the method: gain, delay, upper-gain, none"/>
  <arg name="iterations" default="40" description="model-based iterations after the Sobol design"/>
  <arg name="resume" default="false" description="continue the run in out"/>
  <arg name="bag" default="$(var out)/bag" description="the recorder's bag directory (a new one when resuming)"/>
  <arg name="profile" default="nominal" description="plant profile: nominal or twin"/>
  <arg name="scenario" default="standard" description="perturbation scenario of the episodes"/>
  <arg name="params_file" default="$(dirname)/../config/optimizer.yaml" description="an extra ROS 2 parameter file read by every node (your overrides)"/>

  <node pkg="furuta_mobo" exec="furuta" name="plant" args="node plant" on_exit="shutdown">
    <param from="$(var params_file)"/>
    <param name="profile" value="$(var profile)"/>
    <param name="joint_state_every" value="10"/>
  </node>
  <node pkg="furuta_mobo" exec="furuta" name="controller" args="node controller" on_exit="shutdown">
    <param from="$(var params_file)"/>
  </node>
  <node pkg="furuta_mobo" exec="furuta" name="evaluator" args="node evaluator" on_exit="shutdown">
    <param from="$(var params_file)"/>
    <param name="scenario" value="$(var scenario)"/>
    <param name="robustness_kind" value="$(var robustness)"/>
  </node>
  <node pkg="furuta_mobo" exec="furuta" name="recorder" args="node recorder" on_exit="shutdown">
    <param from="$(var params_file)"/>
    <param name="bag" value="$(var bag)"/>
  </node>
  <node pkg="furuta_mobo" exec="furuta" name="optimizer" args="node optimizer" on_exit="shutdown">
    <param from="$(var params_file)"/>
    <param name="out" value="$(var out)"/>
    <param name="method" value="$(var method)"/>
    <param name="iterations" value="$(var iterations)"/>
    <param name="resume" value="$(var resume)"/>
    <param name="listeners" value="2"/>
  </node>
</launch>
