"""camera: the robot from the subject's viewpoint as JPEG on camera/image/compressed, posed
from joint_states. It renders in its own process (pybullet's CPU renderer; a 320 x 240 frame
takes about 40 ms on a 2-core Xeon) so the sim never waits for a frame between steps; at
most camera_rate frames a second, fewer on a busy machine."""
import io

from PIL import Image
from sensor_msgs.msg import CompressedImage, JointState

from .node_utils import SENSOR_QOS, BciNode, finite, run


class CameraNode(BciNode):
    def __init__(self):
        super().__init__("camera", ["bad_joint_state"])
        env = self.declare_task()
        self.declare_parameter("camera_rate", 5.0, above=0.0, at_most=30.0)
        self.declare_parameter("camera_size", [320, 240])
        p = {n: self.get_parameter(n).value for n in ("camera_rate", "camera_size")}
        if len(p["camera_size"]) != 2 or min(p["camera_size"]) < 1:
            raise ValueError(f"camera_size {list(p['camera_size'])}: a width and a height of 1 pixel or more")
        self.joint_names = list(env.table.joint_names)
        self.scene, self.size = env.scene(), tuple(p["camera_size"])
        self.pose = None  # the last joint_states, in joint_names order
        self.frame = None  # (pose, JPEG) of the last frame rendered: an unchanged pose is not drawn again
        self.image_pub = self.create_publisher(CompressedImage, "camera/image/compressed", SENSOR_QOS)
        self.create_subscription(JointState, "joint_states", self.on_joints, SENSOR_QOS)
        self.create_timer(1.0 / p["camera_rate"], self.publish_frame)

    def on_joints(self, msg: JointState) -> None:
        if list(msg.name) != self.joint_names or len(msg.position) != len(self.joint_names) \
                or not finite(msg.position):
            self.counters.reject("bad_joint_state", f"joints {list(msg.name)}: must be {self.joint_names}, "
                                                    f"one finite position each")
            return
        self.pose = list(msg.position)

    def publish_frame(self) -> None:
        if self.pose is None:
            return
        if self.frame is None or self.frame[0] != self.pose:  # the HF sim stands still through the RL phase
            self.scene.set_joints(self.pose)
            buffer = io.BytesIO()
            Image.fromarray(self.scene.render(*self.size)).save(buffer, format="JPEG", quality=80)
            self.frame = (self.pose, buffer.getvalue())
        msg = CompressedImage(format="jpeg", data=self.frame[1])
        msg.header.stamp = self.get_clock().now().to_msg()
        msg.header.frame_id = "camera"
        self.image_pub.publish(msg)


def main(args=None):
    run(CameraNode, args)
