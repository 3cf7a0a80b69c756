/// Everything that can go wrong in `ssmg-skeleton`.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum SkeletonError {
    /// A parameter is out of range.
    #[error("invalid skeleton config: {0}")]
    InvalidConfig(String),
}
