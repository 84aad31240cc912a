<?xml version="1.0"?>
<!-- hydroarm: the simulated arm, the whole loop on sim time (docs/nodes.md, "Launch").

       ros2 launch hydroarm sim.launch.xml                       # watch it at real time
       ros2 launch hydroarm sim.launch.xml namespace:=/arm2 method:=pseudo_inverse
       ros2 launch hydroarm sim.launch.xml real_time_factor:=0.0 record:=true bag:=bags/run1
       hydroarm-launch sim.launch.xml ...                        # the same without a ROS install

     sim_plant owns time (lock-step, docs/lockstep.md) and publishes the clock; the chain nodes
     follow it (use_sim_time). Two simulated arms on one ROS_DOMAIN_ID need a clock each:
     namespace:=/arm1 clock:=/arm1/clock and namespace:=/arm2 clock:=/arm2/clock. -->
<launch>
  <arg name="namespace" default="/hydroarm" description="namespace of every node, topic and service of this arm"/>
  <arg name="method" default="flow_optimization" description="redundancy resolution of flow_optimizer (hydroarm.yaml resolution.method)"/>
  <arg name="real_time_factor" default="1.0" description="sim time per wall time (0: as fast as the chain answers)"/>
  <arg name="composed" default="false" description="true: the chain in one process (control_chain)"/>
  <arg name="record" default="false" description="true: record a bag with bag_recorder"/>
  <arg name="bag" default="" description="bag directory (empty: bags/run_DATE_TIME)"/>
  <arg name="clock" default="/clock" description="clock topic of this simulation (one per simulated arm on a shared domain)"/>

  <include file="$(find-pkg-share hydroarm)/launch/chain.launch.xml">
    <arg name="namespace" value="$(var namespace)"/>
    <arg name="method" value="$(var method)"/>
    <arg name="use_sim_time" value="true"/>
    <arg name="composed" value="$(var composed)"/>
    <arg name="clock" value="$(var clock)"/>
  </include>

  <node pkg="hydroarm" exec="sim_plant" name="sim_plant" namespace="$(var namespace)">
    <param from="$(find-pkg-share hydroarm)/config/nodes.yaml"/>
    <param name="use_sim_time" value="true"/>
    <param name="real_time_factor" value="$(var real_time_factor)"/>
    <remap from="/clock" to="$(var clock)"/>
  </node>

  <node pkg="hydroarm" exec="bag_recorder" name="bag_recorder" namespace="$(var namespace)" if="$(var record)">
    <param name="use_sim_time" value="true"/>
    <param name="output" value="$(var bag)"/>
    <param name="method" value="$(var method)"/>
    <remap from="/clock" to="$(var clock)"/>
  </node>
</launch>
