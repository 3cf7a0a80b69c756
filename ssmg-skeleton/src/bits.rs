//! Bit-parallel thinning: the same parallel sub-iterations as the work-list thinning in
//! [`crate::thin`], evaluated 64 pixels at a time.
//!
//! The image is packed one bit per pixel, row by row. A sub-iteration computes the
//! eight neighbour planes of a word with shifts and decides deletion with a boolean
//! formula: a border pixel (its neighbour in the sub-iteration's direction is
//! background) goes when its Yokoi 8-connectivity number is 1 (it is simple) and it has
//! at least two neighbours (it is not an end). For a border pixel that is exactly the
//! table [`crate::thin::DELETABLE`] (checked over all 256 neighbourhoods in a test), so
//! both thinnings delete the same pixels in the same sub-iterations.
//!
//! Only words whose 3 x 3 word neighbourhood changed in the last four sub-iterations are
//! evaluated again: a word that saw no change since its last test for a direction gives
//! the same answer (nothing to delete).
//!
//! Yokoi's number: S. Yokoi, J. Toriwaki, T. Fukumura, "Topological properties in
//! digitized binary pictures", Systems Computers Controls 4, 1973.

/// Bit k set where byte k of the 8 bytes `chunk` (each 0 or 1) is 1.
#[inline]
pub(crate) fn byte_mask(chunk: &[u8]) -> u8 {
    let mut b = [0u8; 8];
    b.copy_from_slice(&chunk[..8]);
    let v = u64::from_le_bytes(b) & 0x0101_0101_0101_0101;
    // Byte k times 2^(56 - 7k) lands on bit 56 + k; the other products fall on
    // distinct bits below 56 or beyond 63, so nothing carries into the top byte.
    (v.wrapping_mul(0x0102_0408_1020_4080) >> 56) as u8
}

/// The foreground of a padded image, one bit per pixel.
pub(crate) struct Bits {
    /// Words per row, including one zero word on each side so a word's left and right
    /// neighbours are always in bounds.
    stride: usize,
    rows: usize,
    data: Vec<u64>,
}

impl Bits {
    /// Packs `px` (row-major, `width` x `rows`, 1 = foreground, border rows and columns
    /// background).
    pub(crate) fn pack(px: &[u8], width: usize, rows: usize) -> Self {
        let stride = width.div_ceil(64) + 2;
        let mut data = vec![0u64; stride * rows];
        for (y, row) in px.chunks_exact(width).enumerate() {
            let out = &mut data[y * stride + 1..(y + 1) * stride - 1];
            for (word, chunk) in out.iter_mut().zip(row.chunks(64)) {
                let mut v = 0u64;
                let bytes = chunk.chunks_exact(8);
                let rest = bytes.remainder();
                let mut shift = 0;
                for b in bytes {
                    v |= u64::from(byte_mask(b)) << shift;
                    shift += 8;
                }
                for &p in rest {
                    v |= u64::from(p & 1) << shift;
                    shift += 1;
                }
                *word = v;
            }
        }
        Self { stride, rows, data }
    }

    /// Calls `f` with the index (into the `width`-wide image) of every foreground
    /// pixel, in index order.
    pub(crate) fn for_each_set(&self, width: usize, mut f: impl FnMut(usize)) {
        for y in 0..self.rows {
            let row = &self.data[y * self.stride + 1..(y + 1) * self.stride - 1];
            for (j, &word) in row.iter().enumerate() {
                let mut v = word;
                while v != 0 {
                    let b = v.trailing_zeros() as usize;
                    f(y * width + j * 64 + b);
                    v &= v - 1;
                }
            }
        }
    }

    /// Pixels of word `w` to delete in the sub-iteration whose border direction is
    /// ring position `DIR` (0 N, 2 E, 4 S, 6 W).
    #[inline]
    fn deletable<const DIR: usize>(&self, w: usize) -> u64 {
        let d = &self.data;
        let (up, dn) = (w + self.stride, w - self.stride);
        // Bit x of a plane is the neighbour of pixel x; west is x - 1, east x + 1.
        let east = |r: usize| (d[r] >> 1) | (d[r + 1] << 63);
        let west = |r: usize| (d[r] << 1) | (d[r - 1] >> 63);
        // Most tested words have no border pixel in this direction: leave early.
        let facing = match DIR {
            0 => d[up],
            2 => east(w),
            4 => d[dn],
            _ => west(w),
        };
        let border = d[w] & !facing;
        if border == 0 {
            return 0;
        }
        let x = [
            d[up],
            east(up),
            east(w),
            east(dn),
            d[dn],
            west(dn),
            west(w),
            west(up),
        ];
        // Yokoi's terms, one per edge neighbour: background there and foreground on
        // one of the next two ring positions.
        let t0 = !x[0] & (x[1] | x[2]);
        let t1 = !x[2] & (x[3] | x[4]);
        let t2 = !x[4] & (x[5] | x[6]);
        let t3 = !x[6] & (x[7] | x[0]);
        let (a, b) = (t0 ^ t1, t0 & t1);
        let (e, f) = (t2 ^ t3, t2 & t3);
        let one = (a ^ e) & !(b | f);
        let (mut seen1, mut seen2) = (0u64, 0u64);
        for &v in &x {
            seen2 |= seen1 & v;
            seen1 |= v;
        }
        border & one & seen2
    }

    /// The deletions of one sub-iteration over the words `active`.
    fn collect<const DIR: usize>(&self, active: &[u32], deletions: &mut Vec<(u32, u64)>) {
        for &w in active {
            let del = self.deletable::<DIR>(w as usize);
            if del != 0 {
                deletions.push((w, del));
            }
        }
    }

    /// Thins in place: rounds of north, south, east and west sub-iterations until a
    /// round deletes nothing.
    pub(crate) fn thin(&mut self) {
        const DIRECTIONS: [usize; 4] = [0, 4, 2, 6];
        let n = self.data.len();
        // `last[w]`: the last sub-iteration that changed something in w's 3 x 3 word
        // neighbourhood. Sub-iterations count from 4, and every word starts as changed
        // at 3, so each is tested once in every direction.
        let mut last = vec![3u32; n];
        let mut listed = vec![false; n];
        let mut active: Vec<u32> = Vec::new();
        // The border rows and padding words are empty, so every non-empty word has all
        // its neighbour words in bounds.
        for (w, &v) in self.data.iter().enumerate() {
            if v != 0 {
                listed[w] = true;
                active.push(w as u32);
            }
        }
        let mut deletions: Vec<(u32, u64)> = Vec::new();
        let mut touched: Vec<u32> = Vec::new();
        let mut s = 4u32;
        while !active.is_empty() {
            deletions.clear();
            match DIRECTIONS[(s % 4) as usize] {
                0 => self.collect::<0>(&active, &mut deletions),
                2 => self.collect::<2>(&active, &mut deletions),
                4 => self.collect::<4>(&active, &mut deletions),
                _ => self.collect::<6>(&active, &mut deletions),
            }
            touched.clear();
            for &(w, del) in &deletions {
                let w = w as usize;
                self.data[w] &= !del;
                // A deleted pixel is seen by the rows above and below at about the
                // same bits, and by the words beside only from their edge bits.
                let (left, right) = (usize::from(del & 1 != 0), usize::from(del >> 63 != 0));
                for u in [w - self.stride, w, w + self.stride] {
                    for v in u - left..=u + right {
                        last[v] = s;
                        if !listed[v] {
                            touched.push(v as u32);
                        }
                    }
                }
            }
            // Words whose neighbourhood changed within the last four sub-iterations
            // are tested next; empty words can never delete again.
            let data = &self.data;
            active.retain(|&w| {
                let keep = last[w as usize] + 4 > s && data[w as usize] != 0;
                listed[w as usize] = keep;
                keep
            });
            for &v in &touched {
                let vi = v as usize;
                // (Padding words are always empty, so they never join.)
                if !listed[vi] && data[vi] != 0 {
                    listed[vi] = true;
                    active.push(v);
                }
            }
            s += 1;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::thin::DELETABLE;

    /// A 3 x 3 patch per neighbourhood code, side by side in one row of patches.
    fn patches(codes: &[u8]) -> (Vec<u8>, usize) {
        const RING: [(usize, usize); 8] = [
            (1, 2),
            (2, 2),
            (2, 1),
            (2, 0),
            (1, 0),
            (0, 0),
            (0, 1),
            (0, 2),
        ];
        // Each patch 4 wide (one background column between), plus the padding border.
        let width = codes.len() * 4 + 2;
        let rows = 5;
        let mut px = vec![0u8; width * rows];
        for (k, &code) in codes.iter().enumerate() {
            let x0 = 1 + 4 * k;
            px[2 * width + x0 + 1] = 1;
            for (b, (dx, dy)) in RING.iter().enumerate() {
                if code & (1 << b) != 0 {
                    px[(1 + dy) * width + x0 + dx] = 1;
                }
            }
        }
        (px, width)
    }

    #[test]
    fn the_formula_equals_the_table_for_every_border_neighbourhood() {
        let codes: Vec<u8> = (0..=255).collect();
        let (px, width) = patches(&codes);
        let bits = Bits::pack(&px, width, 5);
        for dir in [0, 2, 4, 6] {
            let mut deleted = vec![false; px.len()];
            for w in 0..bits.data.len() {
                let y = w / bits.stride;
                let j = w % bits.stride;
                if y == 0 || y == 4 || j == 0 || j == bits.stride - 1 {
                    continue;
                }
                let mut v = match dir {
                    0 => bits.deletable::<0>(w),
                    2 => bits.deletable::<2>(w),
                    4 => bits.deletable::<4>(w),
                    _ => bits.deletable::<6>(w),
                };
                while v != 0 {
                    let b = v.trailing_zeros() as usize;
                    deleted[y * width + (j - 1) * 64 + b] = true;
                    v &= v - 1;
                }
            }
            for (k, &code) in codes.iter().enumerate() {
                let centre = 2 * width + 1 + 4 * k + 1;
                let expected = code & (1 << dir) == 0 && DELETABLE[usize::from(code)];
                assert_eq!(deleted[centre], expected, "code {code:08b} dir {dir}");
                // Patch pixels other than the centre are ends or isolated here; the
                // test is about the centre only.
            }
        }
    }

    #[test]
    fn byte_mask_reads_each_byte() {
        for m in 0..=255u8 {
            let bytes: Vec<u8> = (0..8).map(|k| (m >> k) & 1).collect();
            assert_eq!(byte_mask(&bytes), m);
        }
    }

    #[test]
    fn packing_round_trips_through_the_set_pixels() {
        let width = 131;
        let px: Vec<u8> = (0..width * 3)
            .map(|i| u8::from(i % 7 == 0 || i % 13 == 5))
            .collect();
        let bits = Bits::pack(&px, width, 3);
        let mut back = vec![0u8; px.len()];
        bits.for_each_set(width, |i| back[i] = 1);
        assert_eq!(back, px);
    }
}
