<!-- One hardware training on two Quanser Qube Servo 2 at once: a rig per Qube, each under its own
     namespace (/rig1, /rig2: its topics are /rig1/qube/state, /rig1/optimizer/candidate, …), one
     optimizer that sends each free rig the next candidate while the other is still evaluating, and
     one recorder for both rigs' topics.
       furuta launch launch_scripts/rigs.launch.xml out:=runs/lab2 [card_id_1:=0 card_id_2:=1 iterations:=70]
     Each rig is the bridge (its card, by id) with the controller's law in its 500 Hz loop and the
     evaluator, in one process, as in qube.launch.xml. For a third Qube: copy a rig's node with
     namespace /rig3 and its card id, and add /rig3 to the optimizer's and the recorder's `rigs`.
     `furuta train` with the plant qube and N rigs runs the same graph, rig K on card id K-1.
     A rig whose process ends (a crash, the bridge stopped on failed resets) does not end this
     launch (the rigs have no on_exit, as under ROS 2's launch): the optimizer takes a rig with a
     candidate that has been silent for rig_stall_timeout seconds for lost, and hands its candidate
     to the other rig. The optimizer's or the recorder's end ends the launch; every evaluation done
     is in the checkpoint, and `resume:=true` sends the candidates that were out again. -->
<launch>
  <arg name="out" description="run directory: checkpoint after every evaluation and every candidate sent"/>
  <arg name="method" default="mobo-gm" description="mobo-gm, mobo-dm, mobo-ugm or scalar-bo"/>
  <arg name="robustness" default="gain" description="the evaluator's margin, matching the method: gain, delay, upper-gain, none"/>
  <arg name="iterations" default="70" description="model-based iterations after the Sobol design (the paper's hardware runs: 70)"/>
  <arg name="resume" default="false" description="continue the run in out"/>
  <arg name="bag" default="$(var out)/bag" description="the recorder's bag directory (a new one when resuming)"/>
  <arg name="card" default="qube_servo2_usb" description="HIL card type of both Qubes"/>
  <arg name="card_id_1" default="0" description="HIL card identifier of rig 1"/>
  <arg name="card_id_2" default="1" description="HIL card identifier of rig 2"/>
  <arg name="rig_stall_timeout" default="300" description="seconds of silence (no episode request or result) after which a rig with a candidate is taken for lost: past a reset's worst case plus an episode"/>
  <arg name="params_file" default="$(dirname)/../config/qube.yaml" description="an extra ROS 2 parameter file read by every node (your overrides)"/>

  <node pkg="furuta_mobo" exec="furuta" name="rig" namespace="/rig1" args="node plant+evaluator">
    <param from="$(var params_file)"/>
    <param name="profile" value="qube"/>
    <param name="card" value="$(var card)"/>
    <param name="card_id" value="$(var card_id_1)"/>
    <param name="joint_state_every" value="10"/>
    <param name="evaluator:robustness_kind" value="$(var robustness)"/>
    <param name="telemetry_listeners" value="1"/>
  </node>
  <node pkg="furuta_mobo" exec="furuta" name="rig" namespace="/rig2" args="node plant+evaluator">
    <param from="$(var params_file)"/>
    <param name="profile" value="qube"/>
    <param name="card" value="$(var card)"/>
    <param name="card_id" value="$(var card_id_2)"/>
    <param name="joint_state_every" value="10"/>
    <param name="evaluator:robustness_kind" value="$(var robustness)"/>
    <param name="telemetry_listeners" value="1"/>
  </node>
  <node pkg="furuta_mobo" exec="furuta" name="recorder" args="node recorder" on_exit="shutdown">
    <param from="$(var params_file)"/>
    <param name="bag" value="$(var bag)"/>
    <param name="rigs" value="[/rig1, /rig2]"/>
  </node>
  <node pkg="furuta_mobo" exec="furuta" name="optimizer" args="node optimizer" on_exit="shutdown">
    <param from="$(var params_file)"/>
    <param name="out" value="$(var out)"/>
    <param name="method" value="$(var method)"/>
    <param name="iterations" value="$(var iterations)"/>
    <param name="resume" value="$(var resume)"/>
    <param name="rigs" value="[/rig1, /rig2]"/>
    <param name="listeners" value="2"/>
    <param name="rig_stall_timeout" value="$(var rig_stall_timeout)"/>
  </node>
</launch>
