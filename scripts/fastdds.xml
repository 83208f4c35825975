<?xml version="1.0" encoding="UTF-8" ?>
<!-- Fast DDS defaults for the graph's nodes (launch.py points FASTRTPS_DEFAULT_PROFILES_FILE
     here unless it is set already). A reliable writer announces what it has sent every
     heartbeatPeriod, and its readers acknowledge only then: at Fast DDS's 3 s every node
     waited about 3 s at shutdown for its last messages' acknowledgements (wait_for_readers). -->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <data_writer profile_name="bci_writer" is_default_profile="true">
    <times>
      <heartbeatPeriod><sec>0</sec><nanosec>100000000</nanosec></heartbeatPeriod>
    </times>
  </data_writer>
</profiles>
