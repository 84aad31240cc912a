<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS profile of a hydroarm process started on its own (rmw_fastrtps_cpp, the Jazzy
  default): run_node points FASTRTPS_DEFAULT_PROFILES_FILE here unless it is set already (then
  that file is used as it is: copy the data_writer profile below into it). Tests, experiments
  and benchmarks set config/fastdds_loopback.xml (hydroarm_control.experiments.loopback), which
  carries the same data_writer profile.

  Reliable writers' heartbeat period: 50 ms instead of Fast DDS's 3 s. When a node (re)starts, a
  writer often matches the new reader before that reader has matched the writer: the reader
  drops the writer's first samples and keeps every later one back (reliable, in order) until a
  heartbeat lets it ask for the missing ones. With the 3 s default a restarted planner heard no
  joint state and no target point for 3.0-3.2 s after its subscriptions matched, and its own
  commands reached the flow optimizer 3.7 s late, so the lock-step plant nulled the steps in
  between (measured with wall-stamped traces of test/safety/test_restart_multiprocess.py,
  docs/lockstep.md, "When a node (re)starts"). With 50 ms the gap is repaired within a few
  control periods, well inside the plant's re-send period (sim_plant step_timeout_s).
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <data_writer profile_name="hydroarm_writer" is_default_profile="true">
    <times>
      <heartbeatPeriod>
        <sec>0</sec>
        <nanosec>50000000</nanosec>
      </heartbeatPeriod>
    </times>
  </data_writer>
</profiles>
