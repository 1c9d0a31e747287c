"""ocean_current_ros: the rclpy node, a thin adapter over ocean_current_core."""
