#!/usr/bin/env python3
"""A ROS 2 controller for the quadhil plant (docs/ROS2.md): an rclpy node with a PID position
loop, a PD attitude loop and a hover mixer, on simulated time (use_sim_time). It needs rclpy and
the standard messages only (the PyPI wheels ros-rclpy, ros-nav-msgs, ros-sensor-msgs,
ros-geometry-msgs, ros-std-msgs, ros-rosgraph-msgs, ros-rmw-fastrtps-cpp); nothing of quadhil.

    ros2-plant --scenario scenarios/hover.toml &
    python3 clients/ros2/controller.py

The lockstep rule: the plant publishes /odom and the reference for step k, stamped t_k, and waits
for /rotor_speed_command stamped t_k (or, with --command wrench, /thrust_torque_command: the
total thrust and body torques, which the vehicle's own mixer turns into rotor speeds). This node answers each stamp once it has the odometry and
the three reference messages of that stamp, and answers a repeated stamp with the same command.
It exits when /quadhil/status says the flight is done (or failed, or interrupted).
"""

import argparse
import json
import math
import sys

import rclpy
from geometry_msgs.msg import AccelStamped, PoseStamped, TwistStamped, WrenchStamped
from nav_msgs.msg import Odometry
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import String

# The vehicle this controller assumes (Table 1 of the paper).
MASS, GRAVITY, ARM = 1.0, 9.81, 0.25
THRUST_COEFF, DRAG_COEFF = 2.4525e-4, 4.905e-6
INERTIA = (4e-3, 4e-3, 8e-3)
MAX_ROTOR_SPEED = 200.0

LOCKSTEP = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST)
LATCHED = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)


def stamp_ns(header):
    return header.stamp.sec * 1_000_000_000 + header.stamp.nanosec


def euler(q):
    """ZYX Euler angles (roll, pitch, yaw) of a unit quaternion."""
    phi = math.atan2(2 * (q.w * q.x + q.y * q.z), 1 - 2 * (q.x * q.x + q.y * q.y))
    theta = math.asin(max(-1.0, min(1.0, 2 * (q.w * q.y - q.z * q.x))))
    psi = math.atan2(2 * (q.w * q.z + q.x * q.y), 1 - 2 * (q.y * q.y + q.z * q.z))
    return phi, theta, psi


def body_to_world(phi, theta, psi, v):
    """R v with R = Rz(psi) Ry(theta) Rx(phi): Odometry's body twist as a world velocity."""
    cf, sf, ct, st, cp, sp = math.cos(phi), math.sin(phi), math.cos(theta), math.sin(theta), math.cos(psi), math.sin(psi)
    r = ((cp * ct, cp * st * sf - sp * cf, cp * st * cf + sp * sf),
         (sp * ct, sp * st * sf + cp * cf, sp * st * cf - cp * sf),
         (-st, ct * sf, ct * cf))
    return [sum(r[i][j] * v[j] for j in range(3)) for i in range(3)]


class Pid:
    """PID on position (an integral against steady wind), PD on attitude, and the inverse of
    the rotor layout (rotor 1 on +x, 2 on -y, 3 on -x, 4 on +y)."""

    KP, KD, KI = 6.0, 4.5, 3.0
    KP_ATT, KD_ATT = 400.0, 32.0
    KP_YAW, KD_YAW = 100.0, 20.0

    def __init__(self):
        self.integral = [0.0, 0.0, 0.0]

    def wrench(self, h, x, v, attitude, rates, pr, vr, ar, psi_r):
        """Total thrust [N] and body torques [N m] for one step."""
        phi, theta, psi = attitude
        p, q, r = rates
        a = []
        for i in range(3):
            e = pr[i] - x[i]
            self.integral[i] += e * h
            a.append(ar[i] + self.KP * e + self.KD * (vr[i] - v[i]) + self.KI * self.integral[i])
        up = GRAVITY + a[2]
        ax = a[0] * math.cos(psi) + a[1] * math.sin(psi)
        ay = -a[0] * math.sin(psi) + a[1] * math.cos(psi)
        theta_d = math.atan2(ax, up)
        phi_d = math.atan2(-ay * math.cos(theta_d), up)
        thrust = MASS * up / max(math.cos(phi) * math.cos(theta), 0.5)
        yaw_error = math.atan2(math.sin(psi_r - psi), math.cos(psi_r - psi))
        tau_x = INERTIA[0] * (self.KP_ATT * (phi_d - phi) - self.KD_ATT * p)
        tau_y = INERTIA[1] * (self.KP_ATT * (theta_d - theta) - self.KD_ATT * q)
        tau_z = INERTIA[2] * (self.KP_YAW * yaw_error - self.KD_YAW * r)
        return thrust, (tau_x, tau_y, tau_z)

    @staticmethod
    def mix(thrust, torque):
        """Rotor speeds [rad/s] for a thrust and torques: the inverse of the rotor layout."""
        tau_x, tau_y, tau_z = torque
        base = thrust / (4 * THRUST_COEFF)
        roll, pitch, yaw = tau_x / (2 * ARM * THRUST_COEFF), tau_y / (2 * ARM * THRUST_COEFF), tau_z / (4 * DRAG_COEFF)
        squares = (base - pitch + yaw, base - roll - yaw, base + pitch + yaw, base + roll - yaw)
        return [min(math.sqrt(max(s, 0.0)), MAX_ROTOR_SPEED) for s in squares]


class QuadController(Node):
    def __init__(self, namespace, wrench=False):
        super().__init__("quadhil_pd", namespace=namespace, parameter_overrides=[Parameter("use_sim_time", Parameter.Type.BOOL, True)])
        self.pid = Pid()
        self.step_ns = None
        self.state = "waiting"
        self.pending = {}  # stamp -> {"odom": ..., "pose": ..., "twist": ..., "accel": ...}
        self.answered = (None, None)  # the last stamp answered and its command
        self.steps = 0
        self.wrench = wrench
        if wrench:
            self.publisher = self.create_publisher(WrenchStamped, "thrust_torque_command", LOCKSTEP)
        else:
            self.publisher = self.create_publisher(JointState, "rotor_speed_command", LOCKSTEP)
        for topic, kind, key in (("odom", Odometry, "odom"), ("reference/pose", PoseStamped, "pose"),
                                 ("reference/twist", TwistStamped, "twist"), ("reference/accel", AccelStamped, "accel")):
            self.create_subscription(kind, topic, lambda m, key=key: self.heard(key, m), LOCKSTEP)
        self.create_subscription(String, "quadhil/status", self.status, LATCHED)

    def status(self, message):
        s = json.loads(message.data)
        self.step_ns, self.state = s["step_ns"], s["state"]
        if self.state in ("failed", "interrupted"):
            self.get_logger().error(f"the plant {self.state}: {s.get('detail')}")

    def heard(self, key, message):
        stamp = stamp_ns(message.header)
        last, command = self.answered
        if last is not None and stamp <= last:
            if stamp == last and key == "odom":
                self.send(stamp, command)  # the plant repeats a step it still waits for
            return
        slot = self.pending.setdefault(stamp, {})
        slot[key] = message
        if len(slot) == 4 and self.step_ns:
            self.answer(stamp, self.pending.pop(stamp))
            self.pending = {k: v for k, v in self.pending.items() if k > stamp}

    def answer(self, stamp, m):
        o = m["odom"]
        attitude = euler(o.pose.pose.orientation)
        tw = o.twist.twist
        v = body_to_world(*attitude, [tw.linear.x, tw.linear.y, tw.linear.z])
        p = o.pose.pose.position
        rates = (tw.angular.x, tw.angular.y, tw.angular.z)
        rp, rv, ra = m["pose"].pose.position, m["twist"].twist.linear, m["accel"].accel.linear
        psi_r = euler(m["pose"].pose.orientation)[2]
        command = self.pid.wrench(self.step_ns / 1e9, [p.x, p.y, p.z], v, attitude, rates,
                                   [rp.x, rp.y, rp.z], [rv.x, rv.y, rv.z], [ra.x, ra.y, ra.z], psi_r)
        self.answered = (stamp, command)
        self.steps += 1
        self.send(stamp, command)

    def send(self, stamp, command):
        thrust, torque = command
        if self.wrench:
            m = WrenchStamped()
            m.header.frame_id = "base_link"
            m.wrench.force.z = float(thrust)
            m.wrench.torque.x, m.wrench.torque.y, m.wrench.torque.z = (float(t) for t in torque)
        else:
            m = JointState()
            m.name = ["rotor_1", "rotor_2", "rotor_3", "rotor_4"]
            m.velocity = [float(w) for w in Pid.mix(thrust, torque)]
        m.header.stamp.sec, m.header.stamp.nanosec = divmod(stamp, 1_000_000_000)
        self.publisher.publish(m)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--namespace", default="/", help="the plant's namespace (ros2-plant --namespace)")
    parser.add_argument("--command", choices=("rotor-speeds", "wrench"), default="rotor-speeds",
                        help="what to command: rotor speeds (sensor_msgs/JointState) or thrust and torques (geometry_msgs/WrenchStamped)")
    parser.add_argument("--timeout", type=float, default=60.0, help="give up after this many seconds without a message [s]")
    args = parser.parse_args()
    rclpy.init()
    node = QuadController(args.namespace, wrench=args.command == "wrench")
    import time
    heard = time.monotonic()
    before = 0
    try:
        while node.state not in ("done", "failed", "interrupted"):
            rclpy.spin_once(node, timeout_sec=0.1)
            if node.steps != before:
                before, heard = node.steps, time.monotonic()
            elif time.monotonic() - heard > args.timeout:
                print(f"controller.py: nothing from the plant for {args.timeout} s", file=sys.stderr)
                return 3
        print(f"controller.py: {node.steps} steps answered; the plant says {node.state}; sim time {node.get_clock().now().nanoseconds / 1e9} s")
        return 0 if node.state == "done" else 1
    finally:
        node.destroy_node()
        rclpy.shutdown()


if __name__ == "__main__":
    sys.exit(main())
