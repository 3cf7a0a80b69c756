//! Operations on boolean cell masks: the exact Euclidean distance transform and
//! connected regions.

use std::ops::ControlFlow;

use crate::{Cell, Grid};

/// For every cell, the Euclidean distance in metres from its centre to the centre of
/// the nearest `true` cell of `targets` (`f32::INFINITY` when there is none).
///
/// Exact, in O(cells), by the separable lower-envelope algorithm of Felzenszwalb and
/// Huttenlocher ("Distance Transforms of Sampled Functions", Theory of Computing, 2012).
pub fn distance_transform_m(targets: &Grid<bool>) -> Grid<f32> {
    let spec = *targets.spec();
    let (w, h) = (spec.width(), spec.height());
    // Squared distances in cells; a value larger than any real one stands for infinity.
    let big = ((w * w + h * h) as f64 + 1.0) as f32;
    let mut d: Vec<f32> = targets
        .data()
        .iter()
        .map(|&t| if t { 0.0 } else { big })
        .collect();
    let mut f = vec![0.0f32; w.max(h)];
    let mut out = vec![0.0f32; w.max(h)];
    let mut v = vec![0usize; w.max(h)];
    let mut z = vec![0.0f32; w.max(h) + 1];
    // Columns first, then rows.
    for x in 0..w {
        for y in 0..h {
            f[y] = d[y * w + x];
        }
        lower_envelope(&f[..h], &mut out[..h], &mut v, &mut z, big);
        for y in 0..h {
            d[y * w + x] = out[y];
        }
    }
    for y in 0..h {
        f[..w].copy_from_slice(&d[y * w..(y + 1) * w]);
        lower_envelope(&f[..w], &mut out[..w], &mut v, &mut z, big);
        d[y * w..(y + 1) * w].copy_from_slice(&out[..w]);
    }
    let res = spec.resolution_m() as f32;
    let data = d
        .into_iter()
        .map(|s| {
            if s >= big {
                f32::INFINITY
            } else {
                s.sqrt() * res
            }
        })
        .collect();
    Grid::from_vec(spec, data).unwrap_or_else(|_| Grid::new(spec, f32::INFINITY))
}

/// One 1D pass: `out[q] = min_p (q - p)^2 + f[p]`.
fn lower_envelope(f: &[f32], out: &mut [f32], v: &mut [usize], z: &mut [f32], big: f32) {
    let n = f.len();
    if n == 0 {
        return;
    }
    // Skip samples at "infinity": they never form part of the envelope.
    let mut k: isize = -1;
    for q in 0..n {
        if f[q] >= big {
            continue;
        }
        let fq = f[q] + (q * q) as f32;
        loop {
            if k < 0 {
                k = 0;
                v[0] = q;
                z[0] = f32::NEG_INFINITY;
                z[1] = f32::INFINITY;
                break;
            }
            let p = v[k as usize];
            let s = (fq - (f[p] + (p * p) as f32)) / (2.0 * (q as f32 - p as f32));
            if s <= z[k as usize] {
                k -= 1;
                continue;
            }
            k += 1;
            v[k as usize] = q;
            z[k as usize] = s;
            z[k as usize + 1] = f32::INFINITY;
            break;
        }
    }
    if k < 0 {
        out.fill(big);
        return;
    }
    let mut j = 0usize;
    for (q, o) in out.iter_mut().enumerate() {
        while z[j + 1] < q as f32 {
            j += 1;
        }
        let p = v[j];
        let dq = q as f32 - p as f32;
        *o = dq * dq + f[p];
    }
}

/// For every cell, whether the centre of every `true` cell of `targets` is at least
/// `radius_m` from its centre: the same answer as `distance_transform_m(targets)`
/// compared with `>= radius_m`, cell for cell, without the whole transform.
///
/// It looks only `radius_m` around each cell, in O(cells x radius in cells), so it is
/// the fast way to a clearance mask (where a disc of the robot's radius fits).
pub fn farther_than_m(targets: &Grid<bool>, radius_m: f32) -> Grid<bool> {
    let spec = *targets.spec();
    if radius_m.is_nan() {
        return Grid::new(spec, false);
    }
    if radius_m <= 0.0 {
        return Grid::new(spec, true);
    }
    let (w, h) = (spec.width(), spec.height());
    let res = spec.resolution_m() as f32;
    // One cell beyond the radius (in cells): any target farther along either axis is
    // farther than the radius.
    let reach = ((radius_m / res).ceil() as usize)
        .saturating_add(1)
        .min(w.max(h));
    let far = reach + 1;
    // Vertical distance in cells to the nearest target in the column, `far` when none
    // is within `reach`.
    let mut vertical = vec![far; w * h];
    let data = targets.data();
    for x in 0..w {
        let mut run = far;
        for y in 0..h {
            run = if data[y * w + x] {
                0
            } else {
                (run + 1).min(far)
            };
            vertical[y * w + x] = run;
        }
        run = far;
        for y in (0..h).rev() {
            run = if data[y * w + x] {
                0
            } else {
                (run + 1).min(far)
            };
            let v = &mut vertical[y * w + x];
            *v = (*v).min(run);
        }
    }
    // `clear[s]`: a target `s` squared cells away is not closer than the radius, by
    // the transform's own arithmetic.
    let clear: Vec<bool> = (0..=2 * far * far)
        .map(|s| (s as f32).sqrt() * res >= radius_m)
        .collect();
    let mut out = vec![true; w * h];
    // Per row, the column distance to the nearest column with a target within reach:
    // a cell farther than `reach` from all of them is clear without looking.
    let mut near = vec![usize::MAX; w];
    for y in 0..h {
        let row = &vertical[y * w..(y + 1) * w];
        let mut last = None;
        for x in 0..w {
            if row[x] < far {
                last = Some(x);
            }
            near[x] = last.map_or(usize::MAX, |l| x - l);
        }
        last = None;
        for x in (0..w).rev() {
            if row[x] < far {
                last = Some(x);
            }
            if let Some(l) = last {
                near[x] = near[x].min(l - x);
            }
        }
        for x in 0..w {
            if near[x] > reach {
                continue;
            }
            let lo = x.saturating_sub(reach);
            let hi = (x + reach).min(w - 1);
            out[y * w + x] = (lo..=hi).all(|xx| {
                let dy = row[xx];
                let dx = xx.abs_diff(x);
                dy == far || clear[dx * dx + dy * dy]
            });
        }
    }
    Grid::from_vec(spec, out).unwrap_or_else(|_| Grid::new(spec, false))
}

/// The 8-connected region of `true` cells of `mask` that holds `start` (empty when
/// `start` is outside or `false`).
pub fn connected_region(mask: &Grid<bool>, start: Cell) -> Grid<bool> {
    let spec = *mask.spec();
    let mut out = Grid::new(spec, false);
    if let Some(si) = spec.index(start) {
        let go_on = |_, _, _| ControlFlow::Continue(());
        fill_spans(mask, out.data_mut(), vec![si], Connectivity::Eight, go_on);
    }
    out
}

/// Which neighbours a [`fill_spans`] joins: those sharing a side, or corners too.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum Connectivity {
    /// The four cells beside a cell.
    Four,
    /// The eight cells around it.
    Eight,
}

/// Marks in `done` the `true` cells of `mask` joined to the cells of `stack` through
/// cells not yet done, a row span at a time, and tells `on_span(row, first_ix,
/// last_ix)` each span as it is marked; a [`ControlFlow::Break`] from it stops the
/// fill. Returns how many cells it marked, or `None` if it was stopped or `done` is
/// not the mask's size. Cells of `stack` that are off the mask, `false` or done mark
/// nothing.
///
/// Use it for a region's cells where a cell-by-cell flood would cost too much: a
/// span is found by a run along its row, and each run of open cells beside it seeds
/// the next (a flood over the robot's whole region each step, or over the explored
/// floor each skeleton update, was a measurable part of a step on large maps).
///
/// ```
/// use std::ops::ControlFlow;
/// use ssmg_map::{Cell, Connectivity, Grid, GridSpec, fill_spans};
///
/// let mut mask = Grid::new(GridSpec::new(0.1, [0.0, 0.0], 4, 4).unwrap(), false);
/// for c in [Cell::new(0, 0), Cell::new(1, 0), Cell::new(2, 1)] {
///     *mask.get_mut(c).unwrap() = true;
/// }
/// let fill = |connectivity| {
///     let mut done = vec![false; 16];
///     fill_spans(&mask, &mut done, vec![0], connectivity, |_, _, _| ControlFlow::Continue(()))
/// };
/// assert_eq!(fill(Connectivity::Four), Some(2));
/// assert_eq!(fill(Connectivity::Eight), Some(3));
/// ```
pub fn fill_spans(
    mask: &Grid<bool>,
    done: &mut [bool],
    mut stack: Vec<usize>,
    connectivity: Connectivity,
    mut on_span: impl FnMut(usize, usize, usize) -> ControlFlow<()>,
) -> Option<usize> {
    let s = mask.spec();
    let (w, h) = (s.width(), s.height());
    let d = mask.data();
    if done.len() != d.len() {
        return None;
    }
    let corners = usize::from(connectivity == Connectivity::Eight);
    let mut filled = 0;
    while let Some(i) = stack.pop() {
        if i >= d.len() || done[i] || !d[i] {
            continue;
        }
        let (y, row) = (i / w, i / w * w);
        let (mut l, mut r) = (i, i);
        while l > row && d[l - 1] && !done[l - 1] {
            l -= 1;
        }
        while r + 1 < row + w && d[r + 1] && !done[r + 1] {
            r += 1;
        }
        done[l..=r].fill(true);
        filled += r - l + 1;
        if on_span(y, l - row, r - row).is_break() {
            return None;
        }
        // One seed for each run of open cells in the rows above and below the span
        // (one cell wider on each side when corners join).
        let (x0, x1) = (
            (l - row).saturating_sub(corners),
            (r - row + corners).min(w - 1),
        );
        for ny in [y.wrapping_sub(1), y + 1] {
            if ny >= h {
                continue;
            }
            let mut open_before = false;
            for j in (ny * w + x0)..=(ny * w + x1) {
                let open = d[j] && !done[j];
                if open && !open_before {
                    stack.push(j);
                }
                open_before = open;
            }
        }
    }
    Some(filled)
}

/// Offsets of the 8-neighbourhood.
pub(crate) const NEIGHBOURS_8: [(i64, i64); 8] = [
    (-1, -1),
    (0, -1),
    (1, -1),
    (-1, 0),
    (1, 0),
    (-1, 1),
    (0, 1),
    (1, 1),
];

#[cfg(test)]
mod tests {
    use std::collections::VecDeque;

    use super::*;
    use crate::GridSpec;

    fn brute(targets: &Grid<bool>) -> Vec<f32> {
        let s = targets.spec();
        (0..s.len())
            .map(|i| {
                let a = s.cell_at(i);
                (0..s.len())
                    .filter(|&j| targets.data()[j])
                    .map(|j| {
                        let b = s.cell_at(j);
                        let dx = a.ix as f32 - b.ix as f32;
                        let dy = a.iy as f32 - b.iy as f32;
                        (dx * dx + dy * dy).sqrt() * s.resolution_m() as f32
                    })
                    .fold(f32::INFINITY, f32::min)
            })
            .collect()
    }

    /// The 8-connected region by a cell-by-cell breadth-first search: the reference
    /// the span fill is held to.
    fn by_cells(mask: &Grid<bool>, start: Cell) -> Grid<bool> {
        let spec = *mask.spec();
        let mut out = Grid::new(spec, false);
        let Some(si) = spec.index(start).filter(|&i| mask.data()[i]) else {
            return out;
        };
        let (w, h) = (spec.width() as i64, spec.height() as i64);
        let mut queue = VecDeque::from([si]);
        out.data_mut()[si] = true;
        while let Some(i) = queue.pop_front() {
            let (x, y) = ((i % spec.width()) as i64, (i / spec.width()) as i64);
            for (dx, dy) in NEIGHBOURS_8 {
                let (nx, ny) = (x + dx, y + dy);
                if nx < 0 || ny < 0 || nx >= w || ny >= h {
                    continue;
                }
                let j = (ny * w + nx) as usize;
                if mask.data()[j] && !out.data()[j] {
                    out.data_mut()[j] = true;
                    queue.push_back(j);
                }
            }
        }
        out
    }

    fn go_on(_: usize, _: usize, _: usize) -> ControlFlow<()> {
        ControlFlow::Continue(())
    }

    #[test]
    fn a_fill_with_a_done_buffer_of_another_size_or_stopped_marks_nothing_more() {
        let mask = Grid::new(GridSpec::new(0.1, [0.0, 0.0], 5, 3).unwrap(), true);
        let mut short = vec![false; 14];
        assert_eq!(
            fill_spans(&mask, &mut short, vec![0], Connectivity::Four, go_on),
            None
        );
        assert!(short.iter().all(|&d| !d));
        // Seeds off the mask mark nothing; the fill goes on from the others.
        let mut done = vec![false; 15];
        let n = fill_spans(&mask, &mut done, vec![99, 7], Connectivity::Four, go_on);
        assert_eq!(n, Some(15));
        // Stopped after the first span: that span is marked, nothing else.
        let mut done = vec![false; 15];
        let stop = |_: usize, _: usize, _: usize| ControlFlow::Break(());
        assert_eq!(
            fill_spans(&mask, &mut done, vec![7], Connectivity::Eight, stop),
            None
        );
        assert_eq!(done.iter().filter(|&&d| d).count(), 5);
    }

    proptest::proptest! {
        /// With corners the fill is a cell-by-cell search's (and `connected_region`'s,
        /// which it serves), and its spans are the marked cells, each once; by sides
        /// alone it is a subset, closed under side moves.
        #[test]
        fn a_span_fill_is_the_connected_region(
            w in 1usize..20, h in 1usize..20, start in 0usize..400,
            bits in proptest::collection::vec(proptest::bool::weighted(0.6), 400),
        ) {
            let spec = GridSpec::new(0.1, [0.0, 0.0], w, h).unwrap();
            let mask = Grid::from_vec(spec, bits[..w * h].to_vec()).unwrap();
            let start = start % (w * h);
            let want = by_cells(&mask, spec.cell_at(start));
            proptest::prop_assert_eq!(&connected_region(&mask, spec.cell_at(start)), &want);
            let mut done = vec![false; w * h];
            let mut spans = vec![0usize; w * h];
            let n = fill_spans(&mask, &mut done, vec![start], Connectivity::Eight, |y, l, r| {
                for x in l..=r {
                    spans[y * w + x] += 1;
                }
                ControlFlow::Continue(())
            });
            proptest::prop_assert_eq!(&done[..], want.data());
            proptest::prop_assert_eq!(n, Some(want.data().iter().filter(|&&c| c).count()));
            proptest::prop_assert!(spans.iter().zip(&done).all(|(&k, &d)| k == usize::from(d)));
            let mut four = vec![false; w * h];
            fill_spans(&mask, &mut four, vec![start], Connectivity::Four, go_on);
            for i in 0..w * h {
                proptest::prop_assert!(!four[i] || done[i]);
                let (x, y) = (i % w, i / w);
                let sides = [(x > 0).then(|| i - 1), (x + 1 < w).then(|| i + 1), (y > 0).then(|| i - w), (y + 1 < h).then(|| i + w)];
                for j in sides.into_iter().flatten() {
                    proptest::prop_assert!(!(four[i] && mask.data()[j]) || four[j]);
                }
            }
        }
    }

    proptest::proptest! {
        #[test]
        fn edt_matches_brute_force(w in 1usize..12, h in 1usize..12, bits in proptest::collection::vec(proptest::bool::weighted(0.15), 144)) {
            let spec = GridSpec::new(0.1, [0.0, 0.0], w, h).unwrap();
            let g = Grid::from_vec(spec, bits[..w * h].to_vec()).unwrap();
            let fast = distance_transform_m(&g);
            for (a, b) in fast.data().iter().zip(brute(&g)) {
                proptest::prop_assert!((a - b).abs() < 1e-4 || (a.is_infinite() && b.is_infinite()), "{a} vs {b}");
            }
        }
    }

    proptest::proptest! {
        #[test]
        fn farther_than_agrees_with_the_transform(w in 1usize..30, h in 1usize..30, res in 0.02f64..0.2, radius_m in -0.1f32..0.8, on_a_cell in 0u32..60, bits in proptest::collection::vec(proptest::bool::weighted(0.05), 900)) {
            // Half the cases put the radius exactly on a cell distance, where `>=` and
            // `>` part.
            let radius_m = if on_a_cell % 2 == 0 { (on_a_cell as f32).sqrt() * res as f32 } else { radius_m };
            let spec = GridSpec::new(res, [0.0, 0.0], w, h).unwrap();
            let g = Grid::from_vec(spec, bits[..w * h].to_vec()).unwrap();
            let dist = distance_transform_m(&g);
            let fast = farther_than_m(&g, radius_m);
            for (i, (&d, &f)) in dist.data().iter().zip(fast.data()).enumerate() {
                proptest::prop_assert_eq!(d >= radius_m, f, "cell {} at {} m, radius {}", i, d, radius_m);
            }
        }
    }

    #[test]
    fn farther_than_a_nan_radius_is_nowhere() {
        let spec = GridSpec::new(0.1, [0.0, 0.0], 3, 3).unwrap();
        let g = Grid::new(spec, false);
        assert!(farther_than_m(&g, f32::NAN).data().iter().all(|&b| !b));
        assert!(farther_than_m(&g, 0.25).data().iter().all(|&b| b));
    }

    #[test]
    fn region_stops_at_gaps_and_crosses_diagonals() {
        let spec = GridSpec::new(1.0, [0.0, 0.0], 4, 2).unwrap();
        // Row 0: 1 0 1 1 ; row 1: 0 1 0 0 -> all ones 8-connected.
        let g = Grid::from_vec(
            spec,
            vec![true, false, true, true, false, true, false, false],
        )
        .unwrap();
        let r = connected_region(&g, Cell::new(0, 0));
        assert_eq!(r.data().iter().filter(|&&b| b).count(), 4);
        let g2 = Grid::from_vec(
            spec,
            vec![true, false, false, true, false, false, false, false],
        )
        .unwrap();
        assert_eq!(
            connected_region(&g2, Cell::new(0, 0))
                .data()
                .iter()
                .filter(|&&b| b)
                .count(),
            1
        );
        assert!(
            connected_region(&g2, Cell::new(1, 0))
                .data()
                .iter()
                .all(|b| !b)
        );
        assert!(
            connected_region(&g2, Cell::new(9, 9))
                .data()
                .iter()
                .all(|b| !b)
        );
    }
}
