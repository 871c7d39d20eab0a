<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS defaults of the suite's nodes (fsm_runtime.spin points FASTRTPS_DEFAULT_PROFILES_FILE
  here unless it is already set). One change from Fast DDS's defaults: a reliable writer sends
  a heartbeat every 20 ms instead of every 3 s. Readers acknowledge in answer to heartbeats, so
  this is how soon a writer learns what its readers hold: the lock-step plant's pacing
  (fsm_runtime.lossless.Pacer) and every node's acknowledgement wait at shutdown take that long.
-->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <data_writer profile_name="fsm_default_writer" is_default_profile="true">
      <times>
        <heartbeatPeriod>
          <sec>0</sec>
          <nanosec>20000000</nanosec>
        </heartbeatPeriod>
      </times>
    </data_writer>
  </profiles>
</dds>
