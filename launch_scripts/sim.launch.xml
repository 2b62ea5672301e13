<!-- The simulated experiment as three processes over DDS: plant, controller and evaluator.
     Any optimiser (ours, or an external one over Cyclone DDS / rclpy) sends candidates on
     /optimizer/candidate and gets evaluations on /evaluator/evaluation.
       furuta launch launch_scripts/sim.launch.xml [profile:=twin] [scenario:=motor_noise]
       ros2 launch launch_scripts/sim.launch.xml   (with ROS 2 and the furuta_mobo package installed) -->
<launch>
  <arg name="profile" default="nominal" description="plant profile: nominal or twin"/>
  <arg name="scenario" default="standard" description="perturbation scenario of the evaluator's episodes"/>
  <arg name="robustness" default="gain" description="the evaluator's margin: gain, upper-gain, delay or none"/>

  <node pkg="furuta_mobo" exec="furuta" name="plant" args="node plant" on_exit="shutdown">
    <param from="$(dirname)/../config/plant.yaml"/>
    <param name="profile" value="$(var profile)"/>
  </node>
  <node pkg="furuta_mobo" exec="furuta" name="controller" args="node controller" on_exit="shutdown">
    <param from="$(dirname)/../config/controller.yaml"/>
  </node>
  <node pkg="furuta_mobo" exec="furuta" name="evaluator" args="node evaluator" on_exit="shutdown">
    <param from="$(dirname)/../config/evaluator.yaml"/>
    <param name="scenario" value="$(var scenario)"/>
    <param name="robustness_kind" value="$(var robustness)"/>
  </node>
</launch>
