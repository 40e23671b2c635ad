"""pendulum_ros: identify, swing up and balance the thesis's cart-pole and rotary pendulum.

The core modules (params, model, sim, control design, swing-up, supervisor
logic) never import rclpy or message packages; the ROS 2 nodes wrap them.
"""

__version__ = "0.1.0"
