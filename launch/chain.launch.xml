<?xml version="1.0"?>
<!-- hydroarm: the control chain of one arm (included by sim.launch.xml and real.launch.xml).

     target_generator (eq 36), then planner (eq 37), flow_optimizer (eqs 14-34) and
     valve_controller (PID) as three processes, or, with composed:=true, the same three nodes
     in one process (control_chain), handing off by direct calls. Every node reads
     config/nodes.yaml (its /**/<node> section) and runs in `namespace`.

     Runs under `ros2 launch` and under `hydroarm-launch` (docs/nodes.md, "Launch"). -->
<launch>
  <arg name="namespace" default="/hydroarm" description="namespace of every node, topic and service of this arm"/>
  <arg name="method" default="flow_optimization" description="redundancy resolution of flow_optimizer (hydroarm.yaml resolution.method)"/>
  <arg name="use_sim_time" default="true" description="true with sim_plant, false with hardware_bridge"/>
  <arg name="composed" default="false" description="true: planner, flow_optimizer and valve_controller in one process (control_chain)"/>
  <arg name="clock" default="/clock" description="the clock topic the nodes follow under use_sim_time"/>

  <node pkg="hydroarm" exec="target_generator" name="target_generator" namespace="$(var namespace)">
    <param from="$(find-pkg-share hydroarm)/config/nodes.yaml"/>
    <param name="use_sim_time" value="$(var use_sim_time)"/>
    <remap from="/clock" to="$(var clock)"/>
  </node>

  <group unless="$(var composed)">
    <node pkg="hydroarm" exec="planner" name="planner" namespace="$(var namespace)">
      <param from="$(find-pkg-share hydroarm)/config/nodes.yaml"/>
      <param name="use_sim_time" value="$(var use_sim_time)"/>
      <remap from="/clock" to="$(var clock)"/>
    </node>
    <node pkg="hydroarm" exec="flow_optimizer" name="flow_optimizer" namespace="$(var namespace)">
      <param from="$(find-pkg-share hydroarm)/config/nodes.yaml"/>
      <param name="use_sim_time" value="$(var use_sim_time)"/>
      <param name="method" value="$(var method)"/>
      <remap from="/clock" to="$(var clock)"/>
    </node>
    <node pkg="hydroarm" exec="valve_controller" name="valve_controller" namespace="$(var namespace)">
      <param from="$(find-pkg-share hydroarm)/config/nodes.yaml"/>
      <param name="use_sim_time" value="$(var use_sim_time)"/>
      <remap from="/clock" to="$(var clock)"/>
    </node>
  </group>

  <!-- No name here: a __node remap would rename all three nodes of the process. The method
       goes to the flow_optimizer node only (node-specific -p). -->
  <group if="$(var composed)">
    <node pkg="hydroarm" exec="control_chain" namespace="$(var namespace)" ros_args="-p flow_optimizer:method:=$(var method)">
      <param from="$(find-pkg-share hydroarm)/config/nodes.yaml"/>
      <param name="use_sim_time" value="$(var use_sim_time)"/>
      <remap from="/clock" to="$(var clock)"/>
    </node>
  </group>
</launch>
