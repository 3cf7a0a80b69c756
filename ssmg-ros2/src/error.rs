use std::path::PathBuf;

/// Everything that can go wrong in `ssmg-ros2`.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Ros2Error {
    /// A message could not be encoded.
    #[error("cannot encode {0}")]
    Encode(String),
    /// Bytes that are not the message they claim to be.
    #[error("cannot decode {type_name}: {why}")]
    Decode {
        /// The ROS type.
        type_name: &'static str,
        /// What is wrong.
        why: String,
    },
    /// A message that decodes but cannot be used (an encoding we do not read, a size
    /// that disagrees with its data).
    #[error("{topic}: {why}")]
    Unusable {
        /// Where it came from.
        topic: String,
        /// What is wrong.
        why: String,
    },
    /// A transform chain that does not exist or loops.
    #[error("no transform {target} <- {source_frame}: {why}")]
    Transform {
        /// The frame wanted.
        target: String,
        /// The frame given.
        source_frame: String,
        /// Why not.
        why: String,
    },
    /// A bag or config file could not be read.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// A bag that is not a rosbag2 MCAP bag, or lacks what is asked of it.
    #[error("{}: {why}", path.display())]
    Bag {
        /// The bag.
        path: PathBuf,
        /// What is wrong.
        why: String,
    },
    /// The DDS transport failed (joining the domain, creating an endpoint, sending).
    #[error("dds: {0}")]
    Dds(String),
    /// A goal message that is not a goal (not JSON, a field missing, an unknown kind,
    /// an image goal with no picture): what is wrong with it.
    #[error("{0}")]
    Goal(String),
    /// A configuration value out of range.
    #[error("config: {0}")]
    Config(String),
    /// The memory rejected a frame.
    #[error(transparent)]
    Map(#[from] ssmg_map::MapError),
    /// The memory graph failed.
    #[error(transparent)]
    Graph(#[from] ssmg_graph::GraphError),
}
