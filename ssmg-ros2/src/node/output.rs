//! What goes out: the memory (map, graph, value map, plan) and the status.

use std::time::Instant;

use nalgebra::Point2;
use ssmg_graph::Memory;
use ssmg_map::ValueMap;

use crate::Ros2Error;
use crate::msg::StringMsg;
use crate::publish::{path_msg, value_msg};

use super::{RosNode, dds, now_stamp, send_memory};

impl RosNode {
    /// Publishes a memory (a navigator's) as map and graph, and a status.
    pub fn publish_memory(
        &self,
        memory: &Memory,
        status: &serde_json::Value,
    ) -> Result<(), Ros2Error> {
        send_memory(
            (&self.map_pub, &self.graph_pub, &self.status_pub),
            memory,
            &self.config.topics.fixed_frame,
            status,
        )
    }

    /// Publishes a status alone (map and graph stay as last published: they are
    /// transient local), as while a navigator's step is out.
    pub fn publish_status(&self, status: &serde_json::Value) -> Result<(), Ros2Error> {
        self.status_pub
            .publish(StringMsg {
                data: status.to_string(),
            })
            .map_err(dds)
    }

    /// Publishes a navigator's value map and plan (its path through the memory).
    pub fn publish_navigation(
        &self,
        value: &ValueMap,
        path: &[Point2<f64>],
    ) -> Result<(), Ros2Error> {
        let stamp = now_stamp();
        let frame = &self.config.topics.fixed_frame;
        self.value_pub
            .publish(value_msg(value, frame, &stamp))
            .map_err(dds)?;
        self.plan_pub
            .publish(path_msg(path, frame, &stamp))
            .map_err(dds)?;
        Ok(())
    }

    /// Refreshes the memory and publishes map, graph, status and a zero twist.
    pub fn publish(&mut self, now: Instant) -> Result<(), Ros2Error> {
        self.last_publish = Some(now);
        if self.since_refresh > 0 {
            self.memory.refresh();
            self.since_refresh = 0;
        }
        let stats = self.stats();
        let status = serde_json::json!({
            "stage": "mapping",
            "target": null,
            "frames": stats.frames,
            "skipped": stats.skipped,
            "last_event": self.events.last().map(ToString::to_string),
        });
        self.publish_memory(&self.memory, &status)?;
        self.hold_still()
    }
}
