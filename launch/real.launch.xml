<?xml version="1.0"?>
<!-- hydroarm: the real arm through hardware_bridge (UDP to the real-time target), wall time
     (docs/hardware_bridge.md; rehearse on loopback with `fake_target` first).

       ros2 launch hydroarm real.launch.xml                     # bridge waits, managed
       ros2 lifecycle set /hydroarm/hardware_bridge configure   # open the link, check the peer
       ros2 lifecycle set /hydroarm/hardware_bridge activate    # start commanding
       ros2 launch hydroarm real.launch.xml autostart:=true record:=true bag:=bags/arm_run1

     hardware_bridge is a lifecycle node: until it is active it publishes no joint states and
     sends the target null valves, so nothing moves on launch alone (autostart:=true configures
     and activates it at start-up). -->
<launch>
  <arg name="namespace" default="/hydroarm" description="namespace of every node, topic and service of this arm"/>
  <arg name="method" default="flow_optimization" description="redundancy resolution of flow_optimizer (hydroarm.yaml resolution.method)"/>
  <arg name="composed" default="false" description="true: the chain in one process (control_chain)"/>
  <arg name="autostart" default="false" description="true: the bridge configures and activates itself at start-up"/>
  <arg name="bridge_config" default="$(find-pkg-share hydroarm)/config/bridge.yaml" description="the bridge's params file (addresses, ports, timeouts)"/>
  <arg name="record" default="false" description="true: record a bag with bag_recorder"/>
  <arg name="bag" default="" description="bag directory (empty: bags/run_DATE_TIME)"/>

  <node pkg="hydroarm" exec="hardware_bridge" name="hardware_bridge" namespace="$(var namespace)">
    <param from="$(var bridge_config)"/>
    <param name="autostart" value="$(var autostart)"/>
  </node>

  <include file="$(find-pkg-share hydroarm)/launch/chain.launch.xml">
    <arg name="namespace" value="$(var namespace)"/>
    <arg name="method" value="$(var method)"/>
    <arg name="use_sim_time" value="false"/>
    <arg name="composed" value="$(var composed)"/>
  </include>

  <node pkg="hydroarm" exec="bag_recorder" name="bag_recorder" namespace="$(var namespace)" if="$(var record)">
    <param name="output" value="$(var bag)"/>
    <param name="method" value="$(var method)"/>
  </node>
</launch>
