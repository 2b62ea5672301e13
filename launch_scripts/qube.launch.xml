<!-- The paper's hardware training on a Quanser Qube Servo 2: the rig (the plant node on the card,
     through the Quanser HIL SDK, with the controller's law in its loop, and the evaluator), the
     recorder and the optimizer as three processes over DDS. The bridge resets the pendulum before every episode; the launch ends when the optimizer
     has spent its budget, then `furuta report $(var out)` writes the report.
       furuta launch launch_scripts/qube.launch.xml out:=runs/qube1 [iterations:=70 method:=mobo-gm]
     `furuta train` with the plant qube and 70 iterations runs the same graph (optimizer and recorder
     in its own process; see the README). The SDK's libhil.so: QUANSER_HIL_LIBRARY, else its install locations.
     Bridge settings (encoder signs, arm limit, reset) are the `qube` section of the parameter files. -->
<launch>
  <arg name="out" description="run directory: checkpoint after every evaluation"/>
  <arg name="method" default="mobo-gm" description="mobo-gm, mobo-dm, mobo-ugm or scalar-bo"/>
  <arg name="robustness" default="gain" description="the evaluator's margin, matching the method: gain, delay, upper-gain, none"/>
  <arg name="iterations" default="70" description="model-based iterations after the Sobol design (the paper's hardware runs: 70)"/>
  <arg name="resume" default="false" description="continue the run in out"/>
  <arg name="bag" default="$(var out)/bag" description="the recorder's bag directory (a new one when resuming)"/>
  <arg name="card" default="qube_servo2_usb" description="HIL card type"/>
  <arg name="card_id" default="0" description="HIL card identifier"/>
  <arg name="params_file" default="$(dirname)/../config/qube.yaml" description="an extra ROS 2 parameter file read by every node (your overrides)"/>

  <!-- The rig: the bridge, with the controller's law in its 500 Hz loop thread, and the evaluator in
       one process, so the loop and its judgement never cross a network hop. -->
  <node pkg="furuta_mobo" exec="furuta" name="rig" args="node plant+evaluator" on_exit="shutdown">
    <param from="$(var params_file)"/>
    <param name="profile" value="qube"/>
    <param name="card" value="$(var card)"/>
    <param name="card_id" value="$(var card_id)"/>
    <param name="joint_state_every" value="10"/>
    <param name="evaluator:robustness_kind" value="$(var robustness)"/>
    <param name="telemetry_listeners" value="1"/>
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
