//! SSMG-Nav on ROS 2, in pure Rust: no ROS installation and no C library.
//!
//! - [`msg`]: the ROS 2 messages ssmg reads and writes (images, camera info, TF,
//!   odometry, maps, paths, markers) with their plain-CDR encoding, byte for byte what
//!   rosbag2 stores and DDS carries ([`msg::encode`], [`msg::decode`]).
//! - [`convert`]: images to ssmg's colour and depth images (`rgb8`, `bgr8`, `16UC1`
//!   millimetres, `32FC1` metres), camera info to intrinsics, TF to poses, checked.
//! - [`tf`]: a transform buffer (static and timed transforms, chained lookups with a
//!   loop and a missing link named).
//! - [`publish`]: the memory as ROS messages (occupancy grid, graph markers, a plan).
//! - [`bag`]: rosbag2 MCAP files read as a stream in bounded memory, every length
//!   checked before it is read; [`pair`]: RGB-D frames paired by stamp and posed
//!   (shared by replay and the node); [`detections`]: a detector's
//!   `vision_msgs/Detection2DArray` as boxes, masked from depth; [`goal`]: goals from their JSON; [`names`]: ROS 2
//!   name rules for configurations.
//! - [`replay`]: builds a memory (maps, skeleton, memory graph) from a rosbag2 MCAP bag,
//!   colour, depth and pose paired by stamp.
//!
//! - [`node`] (feature `dds`, on by default): the live node on DDS through
//!   `ros2-client`: RGB-D, camera info, TF and goals in, map, graph, status and twists
//!   out; no message stops it. [`driver`] makes it an `ssmg_policy::Driver`, so a
//!   navigator drives a ROS 2 robot. See `docs/guide/ros2.md` for what is here and what is
//!   not.
//!
//! ```
//! use ssmg_ros2::msg::{self, StringMsg};
//! let bytes = msg::encode(&StringMsg { data: "chair".into() })?;
//! assert_eq!(&bytes[..4], &msg::CDR_LE);
//! assert_eq!(msg::decode::<StringMsg>(&bytes)?.data, "chair");
//! # Ok::<(), ssmg_ros2::Ros2Error>(())
//! ```

pub mod bag;
pub mod convert;
pub mod detections;
#[cfg(feature = "dds")]
pub mod driver;
mod error;
pub mod goal;
pub mod msg;
pub mod names;
#[cfg(feature = "dds")]
pub mod node;
pub mod pair;
pub mod perception;
pub mod publish;
pub mod replay;
#[cfg(feature = "testing")]
pub mod testing;
pub mod tf;

pub use error::Ros2Error;
