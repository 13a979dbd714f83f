//! The palm detector's SSD anchors (MediaPipe's SsdAnchorsCalculator with
//! the palm model's options): one centre per output row of the detector.

/// Rows of the palm detector's outputs: 24×24 cells × 2 anchors (stride 8)
/// + 12×12 cells × 6 anchors (the three stride-16 layers merged).
pub const ANCHORS: usize = 2016;

/// Anchor centres (x, y) in the detector's normalised input coordinates, in
/// the model's row order (layer group, then y, x, anchor).
///
/// The palm options are `num_layers 4`, `strides [8, 16, 16, 16]`,
/// `aspect_ratios [1.0]` plus the interpolated-scale anchor (so 2 per layer),
/// `anchor_offset 0.5` and `fixed_anchor_size`: every anchor's size is 1,
/// so only the centres matter and the scales drop out.
pub fn palm_anchors(input_size: usize) -> Vec<[f64; 2]> {
    const STRIDES: [usize; 4] = [8, 16, 16, 16];
    const PER_LAYER: usize = 2;
    let mut out = Vec::with_capacity(ANCHORS);
    let mut layer = 0;
    while layer < STRIDES.len() {
        let mut last = layer;
        let mut n = 0;
        while last < STRIDES.len() && STRIDES[last] == STRIDES[layer] {
            n += PER_LAYER;
            last += 1;
        }
        let cells = input_size.div_ceil(STRIDES[layer]);
        for y in 0..cells {
            for x in 0..cells {
                let centre = [
                    (x as f64 + 0.5) / cells as f64,
                    (y as f64 + 0.5) / cells as f64,
                ];
                out.extend(std::iter::repeat_n(centre, n));
            }
        }
        layer = last;
    }
    out
}
