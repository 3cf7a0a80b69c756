//! The Semantic Skeleton Memory Graph: the persistent memory of lifelong navigation.
//!
//! Not built yet. This crate will own: attaching objects of the object map to the
//! skeleton's nodes (nearest node in free space, then a per-node radius that claims
//! every object within it); node content digests; subgraph queries for prompts;
//! bird's-eye pictures of a node's neighbourhood; and saving and loading the whole
//! memory atomically. It depends on `ssmg-map` and `ssmg-skeleton`.
