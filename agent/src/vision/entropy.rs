//! The paper's complexity signal: the Shannon entropy (bits) of an intensity frame's 8-bit
//! histogram. 0 for a constant frame, 8 when all 256 levels are equally frequent.

use super::Frame;
use crate::units::Bits;

/// Entropy of `frame`'s histogram; an empty frame has none (0 bits).
pub fn frame_entropy(frame: &Frame) -> Bits {
    let mut histogram = [0u32; 256];
    for &p in &frame.pixels {
        histogram[usize::from(p)] += 1;
    }
    let n = frame.pixels.len() as f64;
    if n == 0.0 {
        return Bits(0.0);
    }
    let h = histogram.iter().filter(|&&c| c > 0).map(|&c| f64::from(c) / n).map(|p| -p * p.log2()).sum::<f64>();
    Bits(h.max(0.0))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frame(pixels: Vec<u8>) -> Frame {
        Frame { t_us: 0, width: pixels.len() as u16, height: 1, pixels }
    }

    /// (pixels, bits)
    #[test]
    fn entropy_of_known_histograms() {
        let cases: [(Vec<u8>, f64); 4] = [
            (vec![7; 100], 0.0),
            ((0..=255).collect(), 8.0),
            ([0u8, 255].repeat(50), 1.0),
            ((0..=255).flat_map(|v| [v, v, v]).collect(), 8.0),
        ];
        for (pixels, bits) in cases {
            let h = frame_entropy(&frame(pixels.clone())).0;
            assert!((h - bits).abs() < 1e-12, "{h} bits for {} pixels, expected {bits}", pixels.len());
        }
        assert_eq!(frame_entropy(&frame(vec![])).0, 0.0);
    }
}
