//! Yaskawa MotoROS (ROS-Industrial simple_message over TCP).
