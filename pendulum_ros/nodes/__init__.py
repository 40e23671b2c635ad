"""The ROS 2 nodes: thin rclpy wrappers over the core (the only package that imports rclpy)."""
