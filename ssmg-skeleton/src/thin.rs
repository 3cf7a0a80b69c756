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
//! Speed: the neighbourhood is an 8-bit code looked up in tables built at compile time,
//! the image is padded so there are no bounds checks, and only pixels whose
//! neighbourhood changed since they were last tested for a direction are tested again.
//! Because decisions within a sub-iteration use only the state at its start, the
//! result does not depend on the order pixels are visited.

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
    /// Per pixel, packed so the thinning loop touches one place: bits 0..8 the
    /// neighbourhood code (bit k = ring neighbour k is foreground), bit 8 foreground,
    /// bits 12..16 "on the list for direction d".
    hot: Vec<u16>,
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
            hot: vec![0; n],
            offsets,
        }
    }

    /// The foreground pixels in index order (empty 8-pixel words are skipped whole).
    pub(crate) fn foreground(&self) -> Vec<usize> {
        let mut out = Vec::new();
        let chunks = self.px.chunks_exact(8);
        let tail = chunks.remainder();
        for (w, chunk) in chunks.enumerate() {
            let word = u64::from_ne_bytes(<[u8; 8]>::try_from(chunk).unwrap_or([1; 8]));
            if word == 0 {
                continue;
            }
            out.extend(
                chunk
                    .iter()
                    .enumerate()
                    .filter(|&(_, &b)| b == 1)
                    .map(|(k, _)| w * 8 + k),
            );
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
        self.hot[i] |= FG;
        for k in 0..8 {
            // The neighbour in direction k sees this pixel in direction k + 4.
            let j = self.neighbour(i, k);
            self.hot[j] |= 1 << ((k + 4) % 8);
        }
    }

    /// Makes pixel `i` background.
    #[inline]
    pub(crate) fn clear(&mut self, i: usize) {
        self.px[i] = 0;
        self.unlink(i);
    }

    /// Clears pixel `i`'s foreground bit and its bit in each neighbour's code, leaving
    /// `px` alone (the long thinning run syncs `px` once at the end).
    #[inline]
    fn unlink(&mut self, i: usize) {
        if self.hot[i] & FG == 0 {
            return;
        }
        self.hot[i] &= !FG;
        for k in 0..8 {
            // The neighbour in direction k sees this pixel in direction k + 4.
            let j = self.neighbour(i, k);
            self.hot[j] &= !(1 << ((k + 4) % 8));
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
        self.hot[i] as u8
    }

    /// Sets every pixel's neighbourhood code and foreground bit from `px` in one pass
    /// (after filling `px` directly, cheaper than [`Self::set`] per pixel).
    pub(crate) fn compute_codes(&mut self) {
        let w = self.width + 2;
        self.hot.fill(0);
        for y in 1..=self.height {
            let (up, mid, down) = (
                &self.px[(y + 1) * w..(y + 2) * w],
                &self.px[y * w..(y + 1) * w],
                &self.px[(y - 1) * w..y * w],
            );
            let out = &mut self.hot[y * w + 1..(y + 1) * w - 1];
            for (x, o) in out.iter_mut().enumerate() {
                // x is the padded column minus one; ring: N, NE, E, SE, S, SW, W, NW.
                let c = up[x + 1]
                    | up[x + 2] << 1
                    | mid[x + 2] << 2
                    | down[x + 2] << 3
                    | down[x + 1] << 4
                    | down[x] << 5
                    | mid[x] << 6
                    | up[x] << 7;
                *o = u16::from(c) | (u16::from(mid[x + 1]) << 8);
            }
        }
    }

    #[inline]
    pub(crate) fn neighbour(&self, i: usize, k: usize) -> usize {
        i.wrapping_add_signed(self.offsets[k])
    }

    /// Thins the foreground in place to a topology-preserving skeleton.
    pub(crate) fn thin(&mut self) {
        // Interior pixels are not border pixels in any direction until a neighbour
        // goes; they are queued then.
        let mut work = self.foreground();
        work.retain(|&i| self.code(i) != 0xff);
        self.allowed = self.px.clone();
        self.thin_from(&work, false);
        // The big run leaves `px` stale for speed; one sequential pass brings it back.
        for (p, &h) in self.px.iter_mut().zip(&self.hot) {
            *p = u8::from(h & FG != 0);
        }
        self.finish();
    }

    /// Breaks the 2x2 blocks thinning left, thinning around each fix, until none is
    /// left (bounded: a fix keeps the pixel count, and a pass that fixes nothing ends).
    fn finish(&mut self) {
        let allowed = std::mem::take(&mut self.allowed);
        for _ in 0..16 {
            let changed = self.break_blocks(&allowed);
            if changed.is_empty() {
                break;
            }
            let work = self.neighbours_of(&changed);
            self.thin_from(&work, true);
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
    /// deterministic. Returns the pixels it changed (to thin around them again).
    pub(crate) fn break_blocks(&mut self, allowed: &[u8]) -> Vec<usize> {
        let stride = self.width + 2;
        let mut changed = Vec::new();
        let corners = self.foreground();
        for a in corners {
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
        self.thin_from(&work, true);
    }

    /// `write_px`: keep `px` current while deleting (small runs); otherwise only the
    /// foreground bit of `hot` is, and the caller syncs `px`.
    fn thin_from(&mut self, work: &[usize], write_px: bool) {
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
                let listed_bit = listed(d);
                let border = 1u16 << ring;
                delete.clear();
                delete.resize(current.len(), 0);
                let mut n = 0;
                for &i in &current {
                    let h = self.hot[i as usize];
                    self.hot[i as usize] = h & !listed_bit;
                    // Branch-free: store always, advance only for a deletable pixel.
                    let del = h & FG != 0 && h & border == 0 && DELETABLE[usize::from(h as u8)];
                    delete[n] = i;
                    n += usize::from(del);
                }
                delete.truncate(n);
                // One pass: a neighbour queued here with a code that a later deletion
                // in this list changes is queued again by that deletion.
                for &i in &delete {
                    let i = i as usize;
                    if write_px {
                        self.px[i] = 0;
                    }
                    self.unlink(i);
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
        let h = self.hot[j];
        if h & FG == 0 {
            return;
        }
        let mut add = 0u16;
        for (e, list) in lists.iter_mut().enumerate() {
            let bit = listed(e);
            if h & (1 << DIRECTIONS[e]) == 0 && h & bit == 0 {
                list.push(j as u32);
                add |= bit;
            }
        }
        self.hot[j] = h | add;
    }
}

impl Padded {
    /// Graph-building marks, kept in spare bits of the packed word so a trace reads
    /// them from the cache lines it already reads the codes from.
    #[inline]
    pub(crate) fn mark(&mut self, i: usize, bit: u16) {
        self.hot[i] |= bit;
    }

    /// Whether mark `bit` is set on pixel `i`.
    #[inline]
    pub(crate) fn marked(&self, i: usize, bit: u16) -> bool {
        self.hot[i] & bit != 0
    }

    /// Clears marks `bits` on the pixels `pixels`.
    pub(crate) fn unmark(&mut self, pixels: &[usize], bits: u16) {
        for &i in pixels {
            self.hot[i] &= !bits;
        }
    }
}

/// Mark: the pixel belongs to a graph node.
pub(crate) const NODE: u16 = 1 << 9;
/// Mark: a trace has passed the pixel.
pub(crate) const VISITED: u16 = 1 << 10;

/// The four sub-iteration directions, as ring positions of the neighbour that must be
/// background: north, south, east, west.
const DIRECTIONS: [usize; 4] = [0, 4, 2, 6];

/// Bit of [`Padded::hot`] meaning "on the work list of direction `d`".
const fn listed(d: usize) -> u16 {
    1 << (12 + d)
}

/// Foreground bit of [`Padded::hot`].
const FG: u16 = 1 << 8;

#[cfg(test)]
mod tests {
    use super::*;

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
        p.thin();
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

    #[test]
    fn a_two_by_two_block_keeps_one_component() {
        let out = thin_str(&["....", ".##.", ".##.", "...."]);
        let n: usize = out.iter().map(|r| r.matches('#').count()).sum();
        assert!((1..=2).contains(&n), "{out:#?}");
    }
}
