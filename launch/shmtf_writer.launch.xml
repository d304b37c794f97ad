<!--
  shmtf's writer, one per host: include it once, from the top of a stack's launch tree.

    <include file="$(find-pkg-share shmtf)/launch/shmtf_writer.launch.xml">
      <arg name="use_sim_time" value="$(var use_sim_time)"/>
    </include>

  Every argument is a writer parameter (the help option of shmtf-writer lists them; docs/writer.md).
  An empty segment means $SHMTF_SEGMENT, else /shmtf_domain_<ROS_DOMAIN_ID>: the variable is set
  for the writer only when the argument is given, so a value set outside launch stays in force.
-->
<launch>
  <arg name="segment" default="" description="shared-memory segment name; empty: $SHMTF_SEGMENT or /shmtf_domain_ROS_DOMAIN_ID"/>
  <arg name="max_frames" default="512" description="frames the segment can hold, parents included"/>
  <arg name="ring_capacity" default="1024" description="samples kept per dynamic frame"/>
  <arg name="name_capacity" default="128" description="longest frame id in bytes (a multiple of 8)"/>
  <arg name="cache_time" default="10.0" description="seconds of history a dynamic frame keeps (tf2's cache time)"/>
  <arg name="raw" default="true" description="parse serialized TFMessage CDR in C"/>
  <arg name="heartbeat_hz" default="20.0" description="rate of the header's clock and heartbeat"/>
  <arg name="diagnostics_hz" default="1.0" description="rate of the writer's DiagnosticArray on /diagnostics (0: off)"/>
  <arg name="use_sim_time" default="false" description="follow /clock"/>
  <arg name="output" default="screen" description="where the writer's log goes"/>
  <arg name="respawn" default="true" description="restart the writer if it dies (readers re-attach by themselves)"/>

  <group>
    <!-- scoped to this group: only the writer below gets it -->
    <set_env name="SHMTF_SEGMENT" value="$(var segment)" if="$(eval '&quot;$(var segment)&quot; != &quot;&quot;')"/>
    <node pkg="shmtf" exec="shmtf_writer" name="shmtf_writer" output="$(var output)" respawn="$(var respawn)" respawn_delay="1.0">
      <param name="max_frames" value="$(var max_frames)"/>
      <param name="ring_capacity" value="$(var ring_capacity)"/>
      <param name="name_capacity" value="$(var name_capacity)"/>
      <param name="cache_time" value="$(var cache_time)"/>
      <param name="raw" value="$(var raw)"/>
      <param name="heartbeat_hz" value="$(var heartbeat_hz)"/>
      <param name="diagnostics_hz" value="$(var diagnostics_hz)"/>
      <param name="use_sim_time" value="$(var use_sim_time)"/>
    </node>
  </group>
</launch>
