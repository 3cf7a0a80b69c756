//! Drive mode: the node as a driver's transport, the posed frames, the goals and the
//! base's pose handed out, twists sent.

use ssmg_policy::{NavGoal, Pose2};

use crate::Ros2Error;
use crate::convert::rgb_of;
use crate::goal::parse_goal;
use crate::msg::{Time, Twist};
use crate::pair::PosedFrame;

use super::{Mode, NodeEvent, RosNode, dds, pairer_for, take_all};

impl RosNode {
    /// The base's planar pose in the fixed frame at `stamp`, from TF.
    pub fn base_pose(&self, stamp: &Time) -> Option<Pose2> {
        self.pairer.base_pose(stamp)
    }

    /// Hands posed frames to the caller instead of integrating them: for a driver
    /// whose navigator keeps the memory. The node then publishes nothing on its own.
    pub fn drive(&mut self) {
        self.mode = Mode::Drive;
        self.pairer = pairer_for(&self.config, true);
    }

    /// The newest posed frame not yet taken (older ones are dropped), in drive mode.
    pub fn take_latest(&mut self) -> Option<PosedFrame> {
        let last = self.ready.pop_back();
        self.ready.clear();
        last
    }

    /// The goals that arrived since the last call, in order; a message that is not a
    /// goal becomes a [`NodeEvent::BadGoal`].
    pub fn take_goals(&mut self) -> Vec<NavGoal> {
        for m in take_all(&self.goal_image_sub) {
            match m.and_then(|img| rgb_of(&img)) {
                Ok(rgb) => self.goal_image = Some(rgb),
                Err(why) => self.event(NodeEvent::BadGoal {
                    why: format!("goal image: {why}"),
                }),
            }
        }
        let mut goals = Vec::new();
        for m in take_all(&self.goal_sub) {
            match m.and_then(|m| {
                parse_goal(&m.data, self.goal_image.as_ref()).map_err(|e| e.to_string())
            }) {
                Ok(g) => goals.push(g),
                Err(why) => self.event(NodeEvent::BadGoal { why }),
            }
        }
        goals
    }

    /// Publishes a twist on `cmd_vel`: forward m/s and turn rad/s (counter-clockwise).
    pub fn send_twist(&mut self, v_mps: f64, w_radps: f64) -> Result<(), Ros2Error> {
        let mut t = Twist::default();
        t.linear.x = v_mps;
        t.angular.z = w_radps;
        self.cmd_pub.publish(t).map_err(dds)?;
        self.stats.commands += 1;
        Ok(())
    }

    /// Publishes a zero twist.
    pub fn hold_still(&mut self) -> Result<(), Ros2Error> {
        self.cmd_pub.publish(Twist::default()).map_err(dds)?;
        self.stats.commands += 1;
        Ok(())
    }
}
