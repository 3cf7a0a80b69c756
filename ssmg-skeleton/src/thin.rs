//! Topology-preserving thinning.
//!
//! Each round has four sub-iterations, one per direction (north, south, east, west);
//! a sub-iteration deletes, in parallel, every pixel that is a border pixel in its
//! direction (that neighbour is background), is simple (deleting it changes neither the
//! 8-connected foreground nor the 4-connected background in its neighbourhood) and is
//! not an end pixel (exactly one neighbour). Deleting simple border points of one
//! direction in parallel preserves topology (A. Rosenfeld, "A characterization of
//! parallel thinning algorithms", Information and Control 29, 1975), so the skeleton
//! has one component per free component and one cycle per hole.
//!
//! The full thinning runs bit-parallel ([`crate::bits`]); the work-list version here
//! re-thins around small changes (block fixes, pruned spurs).
//!
//! Speed: the neighbourhood is an 8-bit code looked up in tables built at compile time,
//! the image is padded so there are no bounds checks, and only pixels whose
//! neighbourhood changed since they were last tested for a direction are tested again.
//! Because decisions within a sub-iteration use only the state at its start, the
//! result does not depend on the order pixels are visited.

use crate::bits::Bits;

/// Ring order of the 8-neighbourhood, clockwise from north (y up): N, NE, E, SE, S, SW,
/// W, NW, as (dx, dy).
pub(crate) const RING: [(i64, i64); 8] = [
    (0, 1),
    (1, 1),
    (1, 0),
    (1, -1),
    (0, -1),
    (-1, -1),
    (-1, 0),
    (-1, 1),
];

const fn find(parent: [u8; 8], mut i: usize) -> usize {
    while parent[i] as usize != i {
        i = parent[i] as usize;
    }
    i
}

const fn union(parent: &mut [u8; 8], a: usize, b: usize) {
    let (ra, rb) = (find(*parent, a), find(*parent, b));
    if ra != rb {
        parent[ra] = rb as u8;
    }
}

const fn bit(code: u8, i: usize) -> bool {
    code & (1 << i) != 0
}

/// Whether the centre of a neighbourhood `code` (bit i = ring position i is
/// foreground) is simple for (8, 4) topology.
const fn is_simple(code: u8) -> bool {
    // Foreground 8-components of the ring: consecutive positions are adjacent, and
    // so are edge neighbours two apart (N-E, E-S, S-W, W-N).
    let mut parent = [0, 1, 2, 3, 4, 5, 6, 7];
    let mut i = 0;
    while i < 8 {
        let j = (i + 1) % 8;
        if bit(code, i) && bit(code, j) {
            union(&mut parent, i, j);
        }
        if i % 2 == 0 {
            let k = (i + 2) % 8;
            if bit(code, i) && bit(code, k) {
                union(&mut parent, i, k);
            }
        }
        i += 1;
    }
    let mut t8 = 0;
    let mut i = 0;
    while i < 8 {
        if bit(code, i) && find(parent, i) == i {
            t8 += 1;
        }
        i += 1;
    }
    // Background 4-components of the ring (consecutive positions share an edge) that
    // touch the centre through an edge neighbour (even positions).
    let mut parent = [0, 1, 2, 3, 4, 5, 6, 7];
    let mut i = 0;
    while i < 8 {
        let j = (i + 1) % 8;
        if !bit(code, i) && !bit(code, j) {
            union(&mut parent, i, j);
        }
        i += 1;
    }
    let mut roots = 0u8;
    let mut i = 0;
    while i < 8 {
        if !bit(code, i) && i % 2 == 0 {
            roots |= 1 << find(parent, i);
        }
        i += 1;
    }
    t8 == 1 && roots.is_power_of_two()
}

/// Pixels that may be deleted: simple and not an end (more than one neighbour).
pub(crate) const DELETABLE: [bool; 256] = {
    let mut t = [false; 256];
    let mut c = 0;
    while c < 256 {
        t[c] = is_simple(c as u8) && (c as u8).count_ones() > 1;
        c += 1;
    }
    t
};

/// Crossing number: 0-to-1 transitions around the ring.
pub(crate) const CROSSING: [u8; 256] = {
    let mut t = [0u8; 256];
    let mut c = 0;
    while c < 256 {
        let mut n = 0;
        let mut i = 0;
        while i < 8 {
            let a = (c >> i) & 1;
            let b = (c >> ((i + 1) % 8)) & 1;
            if a == 0 && b == 1 {
                n += 1;
            }
            i += 1;
        }
        t[c] = n;
        c += 1;
    }
    t
};

/// A binary image with a one-pixel background border, so every pixel of interest has
/// all eight neighbours in bounds.
#[derive(Debug, Clone, PartialEq, Eq)]
pub(crate) struct Padded {
    pub(crate) width: usize,
    pub(crate) height: usize,
    /// Where foreground may be (the input before thinning): the block fix may move a
    /// pixel, but only inside it.
    allowed: Vec<u8>,
    /// (width + 2) x (height + 2), row-major, 1 = foreground. Write through
    /// [`Self::set`] and [`Self::clear`], which keep the neighbour codes current.
    pub(crate) px: Vec<u8>,
    /// Per pixel, the neighbourhood code: bit k = ring neighbour k is foreground. A
    /// byte, so a graph build's random walk over it stays in cache.
    codes: Vec<u8>,
    /// Per pixel, bit d: on the work list of direction d.
    listed: Vec<u8>,
    offsets: [isize; 8],
}

impl Padded {
    pub(crate) fn new(width: usize, height: usize) -> Self {
        let stride = (width + 2) as isize;
        let offsets = RING.map(|(dx, dy)| dy as isize * stride + dx as isize);
        let n = (width + 2) * (height + 2);
        Self {
            width,
            height,
            px: vec![0; n],
            allowed: Vec::new(),
            codes: vec![0; n],
            listed: vec![0; n],
            offsets,
        }
    }

    /// The foreground pixels in index order (empty 8-pixel words are skipped whole).
    #[cfg(test)]
    pub(crate) fn foreground(&self) -> Vec<usize> {
        let mut out = Vec::new();
        let chunks = self.px.chunks_exact(8);
        let tail = chunks.remainder();
        for (w, chunk) in chunks.enumerate() {
            let mut m = crate::bits::byte_mask(chunk);
            while m != 0 {
                out.push(w * 8 + m.trailing_zeros() as usize);
                m &= m - 1;
            }
        }
        let base = self.px.len() - tail.len();
        out.extend(
            tail.iter()
                .enumerate()
                .filter(|&(_, &b)| b == 1)
                .map(|(k, _)| base + k),
        );
        out
    }

    /// Makes pixel `i` foreground.
    #[inline]
    pub(crate) fn set(&mut self, i: usize) {
        if self.px[i] == 1 {
            return;
        }
        self.px[i] = 1;
        for k in 0..8 {
            // The neighbour in direction k sees this pixel in direction k + 4.
            let j = self.neighbour(i, k);
            self.codes[j] |= 1 << ((k + 4) % 8);
        }
    }

    /// Makes pixel `i` background.
    #[inline]
    pub(crate) fn clear(&mut self, i: usize) {
        if self.px[i] == 0 {
            return;
        }
        self.px[i] = 0;
        for k in 0..8 {
            let j = self.neighbour(i, k);
            self.codes[j] &= !(1 << ((k + 4) % 8));
        }
    }

    /// Padded index of pixel (x, y) of the unpadded image.
    #[inline]
    pub(crate) const fn at(&self, x: usize, y: usize) -> usize {
        (y + 1) * (self.width + 2) + x + 1
    }

    /// Unpadded (x, y) of a padded index.
    #[inline]
    pub(crate) const fn xy(&self, i: usize) -> (usize, usize) {
        (i % (self.width + 2) - 1, i / (self.width + 2) - 1)
    }

    #[inline]
    pub(crate) fn code(&self, i: usize) -> u8 {
        self.codes[i]
    }

    #[inline]
    pub(crate) fn neighbour(&self, i: usize, k: usize) -> usize {
        i.wrapping_add_signed(self.offsets[k])
    }

    /// Thins the foreground (as `px` has it; the codes need not be current) in place
    /// to a topology-preserving skeleton, 64 pixels at a time. Returns the skeleton's
    /// pixels in index order.
    pub(crate) fn thin(&mut self) -> Vec<usize> {
        let (w, rows) = (self.width + 2, self.height + 2);
        self.allowed = self.px.clone();
        let mut bits = Bits::pack(&self.px, w, rows);
        bits.thin();
        self.px.fill(0);
        self.codes.fill(0);
        let mut fg = Vec::new();
        bits.for_each_set(w, |i| fg.push(i));
        for &i in &fg {
            self.set(i);
        }
        self.finish(&mut fg);
        fg
    }

    /// The same thinning by work lists alone (the path small re-thinnings take): the
    /// reference the bit-parallel one is tested against.
    #[cfg(test)]
    pub(crate) fn thin_by_lists(&mut self) {
        self.allowed = self.px.clone();
        let fg = self.foreground();
        self.codes.fill(0);
        self.px.fill(0);
        for &i in &fg {
            self.set(i);
        }
        let work: Vec<usize> = fg
            .iter()
            .copied()
            .filter(|&i| self.code(i) != 0xff)
            .collect();
        self.thin_from(&work);
        let mut fg = self.foreground();
        self.finish(&mut fg);
    }

    /// Breaks the 2x2 blocks thinning left, thinning around each fix, until none is
    /// left (bounded: a fix keeps the pixel count, and a pass that fixes nothing ends).
    /// `fg`, the foreground in index order, is kept so.
    fn finish(&mut self, fg: &mut Vec<usize>) {
        let allowed = std::mem::take(&mut self.allowed);
        for _ in 0..16 {
            let changed = self.break_blocks(&allowed, fg);
            if changed.is_empty() {
                break;
            }
            let work = self.neighbours_of(&changed);
            self.thin_from(&work);
            fg.extend(changed);
            fg.retain(|&i| self.px[i] == 1);
            fg.sort_unstable();
            fg.dedup();
        }
        self.allowed = allowed;
    }

    fn neighbours_of(&self, pixels: &[usize]) -> Vec<usize> {
        let mut work: Vec<usize> = pixels
            .iter()
            .flat_map(|&i| (0..8).map(move |k| (i, k)))
            .map(|(i, k)| self.neighbour(i, k))
            .chain(pixels.iter().copied())
            .filter(|&j| self.px[j] == 1)
            .collect();
        work.sort_unstable();
        work.dedup();
        work
    }

    /// Dissolves 2x2 blocks of foreground that deletion alone cannot thin (four
    /// branches meeting at the block's corners make every pixel of it necessary). For a
    /// block pixel `P` it looks for a neighbour `Q` allowed by `allowed` such that
    /// adding `Q` is the addition of a simple point and deleting `P` afterwards is the
    /// deletion of a simple point: both keep the topology, and the branch that needed
    /// `P` now runs through `Q`. Blocks are visited in index order, so the result is
    /// deterministic. `corners`: the foreground in index order. Returns the pixels it
    /// changed (to thin around them again).
    pub(crate) fn break_blocks(&mut self, allowed: &[u8], corners: &[usize]) -> Vec<usize> {
        let stride = self.width + 2;
        let mut changed = Vec::new();
        for &a in corners {
            // Each block once, by its lowest-index corner; a fix may leave another
            // block at the same corner, so look again until it is gone or stays.
            while self.px[a] == 1 {
                let block = [a, a + 1, a + stride, a + stride + 1];
                if !(block.iter().all(|&i| self.px[i] == 1)
                    && self.dissolve(block, allowed, &mut changed))
                {
                    break;
                }
            }
        }
        changed
    }

    fn dissolve(&mut self, block: [usize; 4], allowed: &[u8], changed: &mut Vec<usize>) -> bool {
        // A block pixel that is simple goes by plain deletion.
        for &p in &block {
            if DELETABLE[self.code(p) as usize] {
                self.clear(p);
                changed.push(p);
                return true;
            }
        }
        for &p in &block {
            for k in 0..8 {
                let q = self.neighbour(p, k);
                if self.px[q] == 1 || allowed[q] == 0 || !is_simple(self.code(q)) {
                    continue;
                }
                self.set(q);
                if DELETABLE[self.code(p) as usize] {
                    self.clear(p);
                    // No new block, and no one-pixel stub.
                    if !self.in_block(q) && self.code(q).count_ones() >= 2 {
                        changed.extend([p, q]);
                        return true;
                    }
                    self.set(p);
                }
                self.clear(q);
            }
        }
        false
    }

    /// Whether pixel `i` is part of a 2x2 block of foreground.
    fn in_block(&self, i: usize) -> bool {
        let stride = self.width + 2;
        let fg = |j: usize| self.px[j] == 1;
        // The four blocks holding i, by the corner that has the lowest index.
        [0, 1, stride, stride + 1].iter().any(|&back| {
            let c = i - back;
            fg(c) && fg(c + 1) && fg(c + stride) && fg(c + stride + 1)
        })
    }

    /// Thins again after the pixels at `removed` were cleared: only their neighbours
    /// can have become deletable.
    pub(crate) fn thin_around(&mut self, removed: &[usize]) {
        // Deleting pixels cannot make a 2x2 block, so no block fix is needed here.
        let work = self.neighbours_of(removed);
        self.thin_from(&work);
    }

    /// Runs the sub-iterations from the pixels `work` on, testing again only pixels
    /// whose neighbourhood changed.
    fn thin_from(&mut self, work: &[usize]) {
        // One list per direction (N, S, E, W) of the pixels to test for it: those whose
        // neighbourhood changed since they were last tested for that direction. The
        // order within a list does not matter: decisions in a sub-iteration only read
        // the state at its start.
        let mut lists: [Vec<u32>; 4] = Default::default();
        for &i in work {
            self.enqueue(i, &mut lists);
        }
        let mut delete: Vec<u32> = Vec::new();
        while lists.iter().any(|l| !l.is_empty()) {
            for (d, ring) in DIRECTIONS.into_iter().enumerate() {
                let current = std::mem::take(&mut lists[d]);
                let listed_bit = 1u8 << d;
                let border = 1u8 << ring;
                delete.clear();
                delete.resize(current.len(), 0);
                let mut n = 0;
                for &i in &current {
                    let i = i as usize;
                    self.listed[i] &= !listed_bit;
                    let c = self.codes[i];
                    // Branch-free: store always, advance only for a deletable pixel.
                    let del = self.px[i] != 0 && c & border == 0 && DELETABLE[usize::from(c)];
                    delete[n] = i as u32;
                    n += usize::from(del);
                }
                delete.truncate(n);
                // One pass: a neighbour queued here with a code that a later deletion
                // in this list changes is queued again by that deletion.
                for &i in &delete {
                    let i = i as usize;
                    self.clear(i);
                    for k in 0..8 {
                        let j = self.neighbour(i, k);
                        self.enqueue(j, &mut lists);
                    }
                }
            }
        }
    }
}

impl Padded {
    /// Puts foreground pixel `j` on the list of every direction in which it is a border
    /// pixel and that it is not on yet. (It becomes a border pixel in another direction
    /// only when that neighbour is deleted, and is queued again then.)
    #[inline]
    fn enqueue(&mut self, j: usize, lists: &mut [Vec<u32>; 4]) {
        if self.px[j] == 0 {
            return;
        }
        let (c, l) = (self.codes[j], self.listed[j]);
        let mut add = 0u8;
        for (e, list) in lists.iter_mut().enumerate() {
            let bit = 1u8 << e;
            if c & (1 << DIRECTIONS[e]) == 0 && l & bit == 0 {
                list.push(j as u32);
                add |= bit;
            }
        }
        self.listed[j] = l | add;
    }
}

/// The four sub-iteration directions, as ring positions of the neighbour that must be
/// background: north, south, east, west.
const DIRECTIONS: [usize; 4] = [0, 4, 2, 6];

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn tables_agree_with_simple_cases() {
        assert!(!is_simple(0)); // isolated
        assert!(!is_simple(0xff)); // interior: deleting makes a hole
        assert!(is_simple(0b0000_0001)); // an end pixel is simple, but...
        assert!(!DELETABLE[0b0000_0001]); // ...kept as an end
        assert!(!is_simple(0b0001_0001)); // N and S only: a line's middle
        assert!(is_simple(0b0000_0111)); // N, NE, E: a corner
        assert!(!is_simple(0b0100_0100)); // E and W: a line's middle
        assert_eq!(CROSSING[0b0001_0001], 2);
        assert_eq!(CROSSING[0b0000_0011], 1); // N and NE: one run, an end
        assert_eq!(CROSSING[0b0101_0100], 3);
    }

    fn thin_str(rows: &[&str]) -> Vec<String> {
        let h = rows.len();
        let w = rows[0].len();
        let mut p = Padded::new(w, h);
        for (r, row) in rows.iter().enumerate() {
            for (x, ch) in row.chars().enumerate() {
                let i = p.at(x, h - 1 - r);
                if ch == '#' {
                    p.set(i);
                }
            }
        }
        let _ = p.thin();
        (0..h)
            .map(|r| {
                (0..w)
                    .map(|x| {
                        if p.px[p.at(x, h - 1 - r)] == 1 {
                            '#'
                        } else {
                            '.'
                        }
                    })
                    .collect()
            })
            .collect()
    }

    #[test]
    fn a_thick_bar_becomes_a_line() {
        let out = thin_str(&[
            "..........",
            ".########.",
            ".########.",
            ".########.",
            "..........",
        ]);
        let n: usize = out.iter().map(|r| r.matches('#').count()).sum();
        assert!(out[2].matches('#').count() >= 6, "{out:#?}");
        assert!(n <= 9, "{out:#?}");
    }

    #[test]
    fn a_ring_keeps_its_hole() {
        let out = thin_str(&[
            ".......", ".#####.", ".#####.", ".##.##.", ".#####.", ".#####.", ".......",
        ]);
        assert_eq!(out[3].chars().nth(3), Some('.'));
        let n: usize = out.iter().map(|r| r.matches('#').count()).sum();
        // The smallest 8-connected loop around one pixel has 4 pixels; this ring keeps a few more.
        assert!((4..=12).contains(&n), "{out:#?}");
    }

    /// Random free space: a union of rectangles with speckle (single pixels flipped),
    /// wider than one 64-pixel word so word boundaries are crossed.
    fn random_mask() -> impl Strategy<Value = (usize, usize, Vec<u8>)> {
        (8usize..150, 4usize..50).prop_flat_map(|(w, h)| {
            let rects = proptest::collection::vec((0..w, 0..h, 1..w, 1..h), 1..8);
            let flips = proptest::collection::vec((0..w, 0..h), 0..40);
            (Just(w), Just(h), rects, flips).prop_map(|(w, h, rects, flips)| {
                let mut m = vec![0u8; w * h];
                for (x, y, rw, rh) in rects {
                    for yy in y..(y + rh).min(h) {
                        for xx in x..(x + rw).min(w) {
                            m[yy * w + xx] = 1;
                        }
                    }
                }
                for (x, y) in flips {
                    m[y * w + x] ^= 1;
                }
                (w, h, m)
            })
        })
    }

    fn padded(w: usize, h: usize, m: &[u8]) -> Padded {
        let mut p = Padded::new(w, h);
        for y in 0..h {
            for x in 0..w {
                let i = p.at(x, y);
                p.px[i] = m[y * w + x];
            }
        }
        p
    }

    proptest! {
        #[test]
        fn bit_parallel_thinning_equals_the_work_list_thinning((w, h, m) in random_mask()) {
            let mut bits = padded(w, h, &m);
            let fg = bits.thin();
            prop_assert_eq!(fg, bits.foreground());
            let mut lists = padded(w, h, &m);
            lists.thin_by_lists();
            prop_assert_eq!(&bits.px, &lists.px);
            prop_assert_eq!(&bits.codes, &lists.codes);
        }
    }

    #[test]
    fn a_two_by_two_block_keeps_one_component() {
        let out = thin_str(&["....", ".##.", ".##.", "...."]);
        let n: usize = out.iter().map(|r| r.matches('#').count()).sum();
        assert!((1..=2).contains(&n), "{out:#?}");
    }
}
