//! A 5 x 7 bitmap font for labels on pictures: digits, the letters node labels use, and
//! a few signs. Drawn for this crate (no font files, no licences to track).

/// Glyph cell size in font pixels (5 wide, 7 high) plus one column of spacing.
pub(crate) const GLYPH_W: u32 = 5;
pub(crate) const GLYPH_H: u32 = 7;
pub(crate) const ADVANCE: u32 = 6;

/// Rows top to bottom; bit 4 is the leftmost column.
fn rows(c: char) -> [u8; 7] {
    match c.to_ascii_uppercase() {
        '0' => [0x0e, 0x11, 0x13, 0x15, 0x19, 0x11, 0x0e],
        '1' => [0x04, 0x0c, 0x04, 0x04, 0x04, 0x04, 0x0e],
        '2' => [0x0e, 0x11, 0x01, 0x02, 0x04, 0x08, 0x1f],
        '3' => [0x1f, 0x02, 0x04, 0x02, 0x01, 0x11, 0x0e],
        '4' => [0x02, 0x06, 0x0a, 0x12, 0x1f, 0x02, 0x02],
        '5' => [0x1f, 0x10, 0x1e, 0x01, 0x01, 0x11, 0x0e],
        '6' => [0x06, 0x08, 0x10, 0x1e, 0x11, 0x11, 0x0e],
        '7' => [0x1f, 0x01, 0x02, 0x04, 0x08, 0x08, 0x08],
        '8' => [0x0e, 0x11, 0x11, 0x0e, 0x11, 0x11, 0x0e],
        '9' => [0x0e, 0x11, 0x11, 0x0f, 0x01, 0x02, 0x0c],
        'C' => [0x0e, 0x11, 0x10, 0x10, 0x10, 0x11, 0x0e],
        'E' => [0x1f, 0x10, 0x10, 0x1e, 0x10, 0x10, 0x1f],
        'I' => [0x0e, 0x04, 0x04, 0x04, 0x04, 0x04, 0x0e],
        'J' => [0x07, 0x02, 0x02, 0x02, 0x02, 0x12, 0x0c],
        'N' => [0x11, 0x19, 0x15, 0x13, 0x11, 0x11, 0x11],
        'O' => [0x0e, 0x11, 0x11, 0x11, 0x11, 0x11, 0x0e],
        '#' => [0x0a, 0x0a, 0x1f, 0x0a, 0x1f, 0x0a, 0x0a],
        '-' => [0x00, 0x00, 0x00, 0x1f, 0x00, 0x00, 0x00],
        ' ' => [0; 7],
        // Anything else: a hollow box, visibly "unknown glyph".
        _ => [0x1f, 0x11, 0x11, 0x11, 0x11, 0x11, 0x1f],
    }
}

/// Whether font pixel (x, y) of `c` is ink.
pub(crate) fn ink(c: char, x: u32, y: u32) -> bool {
    x < GLYPH_W && y < GLYPH_H && rows(c)[y as usize] & (0x10 >> x) != 0
}

/// Width of a label in font pixels.
pub(crate) fn text_width(text: &str) -> u32 {
    let n = text.chars().count() as u32;
    (n * ADVANCE).saturating_sub(1)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_digit_has_a_distinct_glyph() {
        let glyphs: Vec<[u8; 7]> = ('0'..='9').map(rows).collect();
        for (i, a) in glyphs.iter().enumerate() {
            assert!(a.iter().any(|&r| r != 0), "digit {i} is blank");
            for b in &glyphs[i + 1..] {
                assert_ne!(a, b);
            }
            assert!(
                a.iter().all(|&r| r < 0x20),
                "digit {i} is wider than 5 columns"
            );
        }
    }

    #[test]
    fn ink_is_false_outside_the_glyph() {
        assert!(ink('1', 2, 0));
        assert!(!ink('1', 5, 0));
        assert!(!ink('8', 0, 7));
        assert_eq!(text_width("12"), 11);
        assert_eq!(text_width(""), 0);
    }
}
