"""sim: runs the task core, executes released actions, publishes states and episodes.

Non-query actions are applied at once; a queried action takes `pace_s` (the robot is
animated at `frame_rate` on `joint_states` and in the subject's window meanwhile) before the
next state is published, so that a person watching can judge it. The moment its first moved
frame is on screen (seen in the window's pixels; without a window, the first moved pose on
`joint_states`) goes out on `onset`: the arbiter stamps the query with it, so ErrP epochs
lock to what the subject saw.
"""
import time

import numpy as np
from bci_msgs.msg import Action, EpisodeResult, LearnerStats, MotionOnset, Phase, State
from rclpy.duration import Duration
from rclpy.time import Time
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from visualization_msgs.msg import Marker, MarkerArray

from .node_utils import LATCHED_QOS, LATEST_QOS, SENSOR_QOS, STREAM_QOS, BciNode, run


class SimNode(BciNode):
    def __init__(self):
        super().__init__("sim", ["bad_action", "stale_action", "busy", "after_phase"])
        seed = self.declare_seed()
        self.env = self.declare_task(seed=seed, reward=self.declare_parameter("reward", "sparse").value)
        self.declare_parameter("joint_state_rate", 30.0, at_least=0.0)
        self.declare_parameter("gui", False)
        # the phase this sim acts in: "hf" (the arbiter's) or "rl" (an RL actor's)
        self.declare_parameter("phase", "hf", one_of=("hf", "rl"))
        self.declare_parameter("first_episode", 0, at_least=0)  # a resumed run goes on with the first run's numbering
        self.declare_parameter("actor_index", -1)   # phase "rl": the RL actor this sim steps for
        self.declare_parameter("frame_rate", 30.0, above=0.0)   # frames per second of a queried action's motion
        p = {n: self.get_parameter(n).value for n in ("joint_state_rate", "gui", "frame_rate")}
        # the pybullet scene of the subject's window; the core never needs it (the camera node renders its own)
        self.view = self.env.scene(gui=True) if p["gui"] else None
        self.joint_period = 1.0 / p["joint_state_rate"] if p["joint_state_rate"] > 0 else 0.0
        self.frame_period = 1.0 / p["frame_rate"]
        self.onset_pub = self.create_publisher(MotionOnset, "onset", STREAM_QOS)
        self.state_pub = self.create_publisher(State, "state", STREAM_QOS)
        self.episode_pub = self.create_publisher(EpisodeResult, "episode", STREAM_QOS)
        self.joint_pub = self.create_publisher(JointState, "joint_states", SENSOR_QOS)
        self.create_subscription(Action, "action", self.on_action, STREAM_QOS)
        self.publish_scene()
        self.subscribe_phase(self.on_phase)
        self.active_phase = {"hf": Phase.PHASE_HF, "rl": Phase.PHASE_RL}[self.get_parameter("phase").value]
        # an RL sim numbers its episodes on from those the PPO learner has from its actor, so that one
        # restarted mid-run (its machine rebooted) draws new start cells, not its first session's again
        self.learner_episodes = 0 if self.active_phase == Phase.PHASE_HF else None  # None: rl/stats not heard yet
        if self.learner_episodes is None:  # the newest of the latched stats (a depth of 1 keeps only that)
            self.create_subscription(LearnerStats, "rl/stats", self.on_learner_stats, LATEST_QOS)
        self.running = False
        self.current = None          # the last published State
        self.motion = None           # the animation timer while a queried action moves
        self.policy_id = ""
        self.last_joints = 0.0

    def publish_scene(self) -> None:
        """What a viewer needs to draw the run, once and latched: the robot's URDF (Foxglove's 3D
        panel moves it with joint_states) and the boxes of the scene in the URDF's root frame."""
        self.description_pub = self.create_publisher(String, "robot_description", LATCHED_QOS)
        self.scene_pub = self.create_publisher(MarkerArray, "scene", LATCHED_QOS)
        self.description_pub.publish(String(data=self.env.robot_description()))
        markers = MarkerArray()
        for i, (name, lo, hi, rgba) in enumerate(self.env.config.scene_boxes()):
            m = Marker(ns=name, id=i, type=Marker.CUBE, action=Marker.ADD, frame_locked=True)
            m.header.frame_id = "world"
            m.header.stamp = self.get_clock().now().to_msg()
            (m.pose.position.x, m.pose.position.y, m.pose.position.z) = (float(v) for v in np.add(lo, hi) / 2)
            m.pose.orientation.w = 1.0
            (m.scale.x, m.scale.y, m.scale.z) = (float(v) for v in np.subtract(hi, lo))
            (m.color.r, m.color.g, m.color.b, m.color.a) = (float(v) for v in rgba)
            markers.markers.append(m)
        self.scene_pub.publish(markers)

    def on_phase(self, msg: Phase) -> None:
        if msg.phase == self.active_phase and not self.running:
            self.running = True
            if self.learner_episodes is not None:
                self.start_episode()
        elif msg.phase != self.active_phase:
            self.running = False

    def on_learner_stats(self, msg: LearnerStats) -> None:
        if len(msg.actor_ids) != len(msg.actor_episodes):
            self.counters.reject("bad_stats", f"rl/stats version {msg.version}: {len(msg.actor_ids)} actor ids for "
                                              f"{len(msg.actor_episodes)} episode counts")
            return
        actor = str(self.get_parameter("actor_index").value)
        count = int(msg.actor_episodes[list(msg.actor_ids).index(actor)]) if actor in msg.actor_ids else 0
        # should older latched stats still come, the count is the largest heard
        heard_first = self.learner_episodes is None
        self.learner_episodes = max(count, self.learner_episodes or 0)
        if heard_first and self.running:
            self.start_episode()

    def start_episode(self) -> None:
        # the next episode, or the learner's count where it is ahead (this sim's session began behind it)
        episode = max(self.env.episode + 1, self.get_parameter("first_episode").value + self.learner_episodes)
        obs, info = self.env.reset(options={"episode": episode})
        self.publish_state(self.make_state(obs, 0.0, False, info))
        self.publish_joints(self.env.joint_angles(info["state_id"]))

    def make_state(self, obs, reward, done, info) -> State:
        msg = State(episode=info["episode"], step=info["step"], state_id=info["state_id"],
                    observation=obs.tolist(), reward=float(reward), done=bool(done),
                    outcome=info["outcome"], optimal_steps=info["optimal_steps"])
        msg.position = self.env.position(info["state_id"]).astype(np.float32)
        msg.header.frame_id = "world"
        return msg

    def publish_state(self, msg: State) -> None:
        msg.header.stamp = self.get_clock().now().to_msg()
        self.current = msg
        self.state_pub.publish(msg)

    def on_action(self, msg: Action) -> None:
        if not 0 <= msg.action < self.env.action_space.n or not np.isfinite(msg.pace_s) or msg.pace_s < 0:
            self.counters.reject("bad_action", f"action {msg.action} / pace {msg.pace_s} out of range")
            return
        cur = self.current
        if not self.running and cur is not None:  # the phase ended while this action was on its way
            self.counters.add("after_phase")
            return
        if not self.running or cur is None or cur.done:
            self.counters.reject("stale_action", f"no state is waiting for an action (episode {msg.episode} step {msg.step})")
            return
        if self.motion is not None:
            self.counters.reject("busy", f"action for step {msg.step} while the last one is still moving")
            return
        if (msg.episode, msg.step) != (cur.episode, cur.step):
            self.counters.reject("stale_action", f"action for episode {msg.episode} step {msg.step}, "
                                                 f"state is episode {cur.episode} step {cur.step}")
            return
        start_joints = self.env.joint_angles(cur.state_id)
        obs, reward, terminated, truncated, info = self.env.step(msg.action)
        self.policy_id = msg.policy_id
        nxt = self.make_state(obs, reward, terminated or truncated, info)
        if msg.queried and msg.pace_s > 0:
            self.animate(start_joints, self.env.joint_angles(info["state_id"]), msg, nxt, info)
            return
        if msg.queried:  # at pace 0 the step is its whole motion: without an onset the arbiter waits onset_timeout_s
            self.publish_onset(msg, self.get_clock().now(), "pose")
        self.finish_step(nxt, info)

    def animate(self, q0, q1, action: Action, nxt, info) -> None:
        """The queried action's motion over pace_s, from its first frame seen moved: the onset."""
        pace, period = action.pace_s, self.frame_period
        pose = lambda fraction: self.env.interpolate(q0, q1, min(1.0, fraction))
        frames = [pose((k + 1) * period / pace) for k in range(max(1, round(pace / period)))]
        tried = frames[:8]
        # a move the workspace blocked shows nothing new, whatever the window may still be drawing
        # of the steps before: no onset on screen for it
        watch = self.view is not None and not np.array_equal(q0, q1)
        seen = self.view.first_seen(tried, period) if watch else None
        shown = seen + 1 if seen is not None else (len(tried) if watch else 1)
        self.publish_joints(frames[shown - 1], show=False)
        now = self.get_clock().now()
        start = now - Duration(seconds=(shown - 1) * period)  # when the first moved frame was posed
        onset = now if seen is not None else start
        self.publish_onset(action, onset, "screen" if seen is not None else (
            "pose" if self.view is not None or not self.joint_period else "joint_states"))

        def tick():  # the final pose shows from one frame before pace_s; the next state follows at pace_s
            elapsed = (self.get_clock().now() - start).nanoseconds * 1e-9
            self.publish_joints(pose((elapsed + period) / pace))
            if elapsed >= pace:
                self.destroy_timer(self.motion)
                self.motion = None
                self.finish_step(nxt, info)

        self.motion = self.create_timer(self.frame_period, tick)

    def publish_onset(self, action: Action, onset: Time, source: str) -> None:
        msg = MotionOnset(episode=action.episode, step=action.step, source=source,
                          delay_s=(onset - Time.from_msg(action.header.stamp)).nanoseconds * 1e-9)
        msg.header.stamp = onset.to_msg()
        self.onset_pub.publish(msg)

    def finish_step(self, nxt: State, info: dict) -> None:
        self.publish_state(nxt)
        if time.monotonic() - self.last_joints >= (self.joint_period or self.frame_period):
            self.publish_joints(self.env.joint_angles(nxt.state_id))  # fast steps: at most joint_state_rate
        if nxt.done:
            result = EpisodeResult(episode=nxt.episode, outcome=nxt.outcome, steps=nxt.step,
                                   optimal_steps=nxt.optimal_steps, spl=float(info["spl"]),
                                   episode_return=float(info["episode_return"]), policy_id=self.policy_id,
                                   start_state_id=self.env.start_state)
            result.header.stamp = nxt.header.stamp
            self.episode_pub.publish(result)
            if self.running:
                self.start_episode()

    def publish_joints(self, angles, show: bool = True) -> None:
        self.last_joints = time.monotonic()
        if self.view is not None and show:
            self.view.set_joints(angles)
        if not self.joint_period:
            return
        msg = JointState(name=self.env.table.joint_names, position=[float(a) for a in angles])
        msg.header.stamp = self.get_clock().now().to_msg()
        self.joint_pub.publish(msg)


def main(args=None):
    run(SimNode, args)
