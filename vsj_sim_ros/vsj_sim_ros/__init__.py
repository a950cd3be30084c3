"""CompAct-VSA simulator: the ROS-free model (`model`) and the ROS 2 node (`sim_node`)."""
