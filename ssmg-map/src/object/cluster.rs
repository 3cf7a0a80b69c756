//! The largest connected voxel cluster of a detection's points: outliers from mask
//! errors are usually detached from the object, so only its largest 26-connected
//! cluster (weighted by point count) is kept.

use std::collections::{BTreeSet, HashMap, HashSet, VecDeque};

use glam::Vec3;

/// Voxel keys of the largest 26-connected cluster of the points' voxels, weighted by
/// point count (ties broken by the smallest key, so the result is deterministic).
pub(super) fn largest_cluster(points: &[Vec3], voxel_m: f32) -> BTreeSet<[i32; 3]> {
    let inv = 1.0 / voxel_m;
    let keys: Vec<[i32; 3]> = points
        .iter()
        .filter_map(|p| {
            let q = (*p * inv).floor();
            (q.is_finite() && q.abs().max_element() < 1e9)
                .then_some([q.x as i32, q.y as i32, q.z as i32])
        })
        .collect();
    let Some(first) = keys.first() else {
        return BTreeSet::new();
    };
    let (mut lo, mut hi) = (*first, *first);
    for k in &keys {
        for a in 0..3 {
            lo[a] = lo[a].min(k[a]);
            hi[a] = hi[a].max(k[a]);
        }
    }
    let dims = [0, 1, 2].map(|a| i64::from(hi[a]) - i64::from(lo[a]) + 1);
    let volume = dims[0] * dims[1] * dims[2];
    // Objects span a few metres at most; a dense array over their bounds beats hashing.
    // A huge bounding box (stray far points) falls back to a sorted sparse set.
    if volume <= 1 << 22 {
        dense_largest_cluster(&keys, lo, dims)
    } else {
        sparse_largest_cluster(keys)
    }
}

fn dense_largest_cluster(keys: &[[i32; 3]], lo: [i32; 3], dims: [i64; 3]) -> BTreeSet<[i32; 3]> {
    let (nx, ny, nz) = (dims[0] as usize, dims[1] as usize, dims[2] as usize);
    let index = |k: &[i32; 3]| {
        ((k[2] - lo[2]) as usize * ny + (k[1] - lo[1]) as usize) * nx + (k[0] - lo[0]) as usize
    };
    // Point count per voxel; 0 means empty. Labels: 0 unvisited, else cluster number.
    let mut count = vec![0u32; nx * ny * nz];
    for k in keys {
        count[index(k)] += 1;
    }
    let mut label = vec![0u32; count.len()];
    let mut best = (0u32, 0u32);
    let mut stack = Vec::new();
    let mut next = 0u32;
    // Scanning in index order (z, then y, then x) visits clusters by their smallest
    // key in that order, which makes the tie-break deterministic.
    for start in 0..count.len() {
        if count[start] == 0 || label[start] != 0 {
            continue;
        }
        next += 1;
        label[start] = next;
        stack.push(start);
        let mut weight = 0u32;
        while let Some(i) = stack.pop() {
            weight += count[i];
            let (x, y, z) = (i % nx, (i / nx) % ny, i / (nx * ny));
            for zz in z.saturating_sub(1)..=(z + 1).min(nz - 1) {
                for yy in y.saturating_sub(1)..=(y + 1).min(ny - 1) {
                    for xx in x.saturating_sub(1)..=(x + 1).min(nx - 1) {
                        let j = (zz * ny + yy) * nx + xx;
                        if count[j] != 0 && label[j] == 0 {
                            label[j] = next;
                            stack.push(j);
                        }
                    }
                }
            }
        }
        if weight > best.0 {
            best = (weight, next);
        }
    }
    let mut out = BTreeSet::new();
    for (i, &l) in label.iter().enumerate() {
        if l == best.1 && l != 0 {
            let (x, y, z) = (i % nx, (i / nx) % ny, i / (nx * ny));
            out.insert([lo[0] + x as i32, lo[1] + y as i32, lo[2] + z as i32]);
        }
    }
    out
}

pub(super) fn sparse_largest_cluster(mut keys: Vec<[i32; 3]>) -> BTreeSet<[i32; 3]> {
    keys.sort_unstable_by_key(|k| [k[2], k[1], k[0]]);
    let mut occupied: HashMap<[i32; 3], u32> = HashMap::new();
    for k in &keys {
        *occupied.entry(*k).or_default() += 1;
    }
    keys.dedup();
    let mut seen: HashSet<[i32; 3]> = HashSet::with_capacity(occupied.len());
    let mut best: (u32, BTreeSet<[i32; 3]>) = (0, BTreeSet::new());
    for start in keys {
        if !seen.insert(start) {
            continue;
        }
        let mut cluster = BTreeSet::new();
        let mut weight = 0u32;
        let mut queue = VecDeque::from([start]);
        while let Some(k) = queue.pop_front() {
            weight += occupied.get(&k).copied().unwrap_or(0);
            cluster.insert(k);
            for dz in -1..=1 {
                for dy in -1..=1 {
                    for dx in -1..=1 {
                        let n = [k[0] + dx, k[1] + dy, k[2] + dz];
                        if occupied.contains_key(&n) && seen.insert(n) {
                            queue.push_back(n);
                        }
                    }
                }
            }
        }
        if weight > best.0 {
            best = (weight, cluster);
        }
    }
    best.1
}
