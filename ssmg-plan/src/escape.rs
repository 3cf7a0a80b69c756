//! The way out of a sliver: a robot that stopped between obstacles can find itself in a
//! small region of the navigable mask that the obstacles' inflation cut off. Planning
//! inside it gives every target up; this finds the shortest way over cells that are
//! passable by another measure (seen free, say) to a region large enough to plan in.

use std::collections::VecDeque;

use ssmg_map::{Cell, Grid};

use crate::reachable_counted;

/// The cells (indices, `from` first) of the shortest 4-connected way from `from` over
/// cells that are navigable or `passable`, within `radius` cells of `from`, to a
/// navigable cell whose region over `nav` holds at least `enough` cells; `None` when
/// there is none.
pub fn escape_way(
    nav: &Grid<bool>,
    passable: impl Fn(usize) -> bool,
    from: Cell,
    radius: usize,
    enough: usize,
) -> Option<Vec<usize>> {
    let spec = *nav.spec();
    let r = radius as i64;
    let (w, h) = (spec.width() as i64, spec.height() as i64);
    let (fx, fy) = (from.ix as i64, from.iy as i64);
    let open = |x: i64, y: i64| {
        (x - fx).pow(2) + (y - fy).pow(2) <= r * r
            && (0..w).contains(&x)
            && (0..h).contains(&y)
            && {
                let i = (y * w + x) as usize;
                nav.data()[i] || passable(i)
            }
    };
    if !open(fx, fy) {
        return None;
    }
    // Breadth-first over the window around `from`; parents as window offsets.
    let side = 2 * r + 1;
    let local = |x: i64, y: i64| ((y - fy + r) * side + (x - fx + r)) as usize;
    let mut parent: Vec<u32> = vec![u32::MAX; (side * side) as usize];
    // Cells of regions already found too small.
    let mut small = Grid::new(spec, false);
    let start = local(fx, fy);
    parent[start] = start as u32;
    let mut queue = VecDeque::from([(fx, fy)]);
    while let Some((x, y)) = queue.pop_front() {
        let i = (y * w + x) as usize;
        if nav.data()[i] && !small.data()[i] {
            let (region, cells) = reachable_counted(nav, spec.cell_at(i));
            if cells >= enough {
                let mut way = Vec::new();
                let (mut lx, mut ly) = (x, y);
                loop {
                    way.push((ly * w + lx) as usize);
                    let k = local(lx, ly);
                    let p = parent[k] as usize;
                    if p == k {
                        break;
                    }
                    (lx, ly) = ((p as i64 % side) + fx - r, (p as i64 / side) + fy - r);
                }
                way.reverse();
                return Some(way);
            }
            for (c, &b) in small.data_mut().iter_mut().zip(region.data()) {
                *c |= b;
            }
        }
        for (dx, dy) in [(1, 0), (-1, 0), (0, 1), (0, -1)] {
            let (nx, ny) = (x + dx, y + dy);
            if open(nx, ny) && parent[local(nx, ny)] == u32::MAX {
                parent[local(nx, ny)] = local(x, y) as u32;
                queue.push_back((nx, ny));
            }
        }
    }
    None
}

#[cfg(test)]
mod tests {
    use proptest::prelude::*;

    use ssmg_map::GridSpec;

    use super::*;
    use crate::reachable_from;

    /// The true cells of a mask.
    fn count(mask: &Grid<bool>) -> usize {
        mask.data().iter().filter(|&&b| b).count()
    }

    /// A random mask pair (navigable, passable) of `w` x `h` cells from bits: about
    /// `nav_pct` percent navigable, `pass_pct` percent of the rest passable.
    fn masks(
        w: usize,
        h: usize,
        bits: &[u8],
        nav_pct: u8,
        pass_pct: u8,
    ) -> (Grid<bool>, Vec<bool>) {
        let spec = GridSpec::new(0.05, [0.0, 0.0], w, h).unwrap_or_else(|_| unreachable!());
        let mut nav = Grid::new(spec, false);
        let mut passable = vec![false; w * h];
        for i in 0..w * h {
            let b = bits[(i * 7 + i / 3) % bits.len()] % 100;
            nav.data_mut()[i] = b < nav_pct;
            passable[i] = b >= nav_pct && (b - nav_pct) < pass_pct;
        }
        (nav, passable)
    }

    #[test]
    fn the_way_out_of_a_sliver_crosses_the_passable_gap() {
        // A 2-cell sliver at x 1..2, a passable gap at x 3..4, a big region beyond.
        let spec = GridSpec::new(0.05, [0.0, 0.0], 20, 5).unwrap_or_else(|_| unreachable!());
        let mut nav = Grid::new(spec, false);
        for x in 5..20 {
            for y in 0..5 {
                nav[Cell::new(x, y)] = true;
            }
        }
        nav[Cell::new(1, 2)] = true;
        nav[Cell::new(2, 2)] = true;
        let gap = |i: usize| matches!(spec.cell_at(i), Cell { ix: 3 | 4, iy: 2 });
        let way = escape_way(&nav, gap, Cell::new(1, 2), 10, 50);
        let cells: Vec<Cell> = way
            .unwrap_or_default()
            .iter()
            .map(|&i| spec.cell_at(i))
            .collect();
        assert_eq!(cells, (1..=5).map(|x| Cell::new(x, 2)).collect::<Vec<_>>());
        // Too far, or not passable: no way.
        assert!(escape_way(&nav, gap, Cell::new(1, 2), 3, 50).is_none());
        assert!(escape_way(&nav, |_| false, Cell::new(1, 2), 10, 50).is_none());
    }

    proptest! {
        #[test]
        fn an_escape_way_is_connected_passable_within_reach_and_ends_in_a_large_region(
            w in 3usize..24, h in 3usize..24,
            bits in proptest::collection::vec(any::<u8>(), 1..200),
            nav_pct in 20u8..90, pass_pct in 0u8..60,
            fx in 0usize..24, fy in 0usize..24,
            radius in 1usize..12, enough in 1usize..40,
        ) {
            let (nav, passable) = masks(w, h, &bits, nav_pct, pass_pct);
            let from = Cell::new(fx % w, fy % h);
            let open = |i: usize| nav.data()[i] || passable[i];
            let spec = *nav.spec();
            if let Some(way) = escape_way(&nav, |i| passable[i], from, radius, enough) {
                prop_assert_eq!(way.first().copied(), spec.index(from));
                let last = *way.last().unwrap_or_else(|| unreachable!());
                prop_assert!(nav.data()[last]);
                prop_assert!(count(&reachable_from(&nav, spec.cell_at(last))) >= enough);
                for pair in way.windows(2) {
                    let (a, b) = (spec.cell_at(pair[0]), spec.cell_at(pair[1]));
                    prop_assert_eq!(a.ix.abs_diff(b.ix) + a.iy.abs_diff(b.iy), 1);
                }
                for &i in &way {
                    let c = spec.cell_at(i);
                    prop_assert!(open(i));
                    let d2 = c.ix.abs_diff(from.ix).pow(2) + c.iy.abs_diff(from.iy).pow(2);
                    prop_assert!(d2 <= radius * radius);
                }
            } else {
                // No open cell 4-connected to `from` within reach is navigable in a
                // large region (a flood fill over the open window checks it).
                let mut seen = vec![false; w * h];
                let mut stack = Vec::new();
                if let Some(i) = spec.index(from).filter(|&i| open(i)) {
                    seen[i] = true;
                    stack.push(i);
                }
                while let Some(i) = stack.pop() {
                    let c = spec.cell_at(i);
                    prop_assert!(
                        !nav.data()[i] || count(&reachable_from(&nav, c)) < enough,
                        "a large region at {:?} was within reach", c
                    );
                    let near = [(1i64, 0i64), (-1, 0), (0, 1), (0, -1)];
                    for (dx, dy) in near {
                        let Some(n) = spec.cell_from_signed(c.ix as i64 + dx, c.iy as i64 + dy)
                        else {
                            continue;
                        };
                        let j = spec.index(n).unwrap_or_else(|| unreachable!());
                        let d2 = n.ix.abs_diff(from.ix).pow(2) + n.iy.abs_diff(from.iy).pow(2);
                        if !seen[j] && open(j) && d2 <= radius * radius {
                            seen[j] = true;
                            stack.push(j);
                        }
                    }
                }
            }
        }
    }
}
