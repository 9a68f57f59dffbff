#!/usr/bin/env python3
"""The controller half of a lockstep step and nothing else, for ros2-latency (scripts/bench-ros2):
an rclpy node that answers each /odom with a /rotor_speed_command (sensor_msgs/JointState) of
the same stamp, on the lockstep's QoS (docs/ROS2.md). Runs until killed."""

import rclpy
from nav_msgs.msg import Odometry
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState

LOCKSTEP = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST)


def main():
    rclpy.init()
    node = Node("quadhil_echo")
    publisher = node.create_publisher(JointState, "rotor_speed_command", LOCKSTEP)

    def answer(odom):
        m = JointState()
        m.header.stamp = odom.header.stamp
        m.velocity = [100.0, 100.0, 100.0, 100.0]
        publisher.publish(m)

    node.create_subscription(Odometry, "odom", answer, LOCKSTEP)
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, rclpy.executors.ExternalShutdownException):
        pass


if __name__ == "__main__":
    main()
