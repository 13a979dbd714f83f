//! Frame → model input: a rotated rectangle of the frame resampled into a
//! square NCHW f32 tensor in [0, 1], exactly as MediaPipe's OpenCV image-to-
//! tensor path does it, because the models were trained and are judged on
//! those pixels: the corners of the rectangle are computed in `f32` (as
//! `cv::RotatedRect::points` does), each output pixel's source position is
//! rounded to 1/32 pixel and sampled bilinearly with 15-bit fixed-point
//! weights (`cv::warpPerspective`, `INTER_LINEAR`), the result is rounded to
//! `u8` and only then scaled by 1/255.

/// A packed RGB8 image the pipeline reads (a camera frame in place).
#[derive(Debug, Clone, Copy)]
pub struct RgbView<'a> {
    pub pixels: &'a [u8],
    pub width: usize,
    pub height: usize,
    /// Bytes from one row to the next (≥ 3 × width).
    pub stride: usize,
}

/// Why bytes are not an RGB8 image of the stated size.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum ViewError {
    #[error("RGB8 image {width}×{height} with stride {stride}: {len} bytes, needs {needed}")]
    TooShort {
        width: usize,
        height: usize,
        stride: usize,
        len: usize,
        needed: usize,
    },
    #[error("RGB8 image {width}×{height}: stride {stride} is less than 3 × width")]
    Stride {
        width: usize,
        height: usize,
        stride: usize,
    },
    #[error("RGB8 image {width}×{height}: empty")]
    Empty { width: usize, height: usize },
}

impl<'a> RgbView<'a> {
    pub fn new(
        pixels: &'a [u8],
        width: usize,
        height: usize,
        stride: usize,
    ) -> Result<Self, ViewError> {
        if width == 0 || height == 0 {
            return Err(ViewError::Empty { width, height });
        }
        if stride < 3 * width {
            return Err(ViewError::Stride {
                width,
                height,
                stride,
            });
        }
        let needed = stride * (height - 1) + 3 * width;
        if pixels.len() < needed {
            return Err(ViewError::TooShort {
                width,
                height,
                stride,
                len: pixels.len(),
                needed,
            });
        }
        Ok(Self {
            pixels,
            width,
            height,
            stride,
        })
    }

    fn pixel(&self, x: i64, y: i64) -> [u8; 3] {
        let i = y as usize * self.stride + 3 * x as usize;
        [self.pixels[i], self.pixels[i + 1], self.pixels[i + 2]]
    }
}

/// What a sample outside the frame reads: zeros (the palm detector's
/// letterbox) or the nearest edge pixel (the landmark crop).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Border {
    Zero,
    Replicate,
}

/// A rectangle of the frame in pixels: centre, size, rotation (radians).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PixelRect {
    pub cx: f64,
    pub cy: f64,
    pub w: f64,
    pub h: f64,
    pub rotation: f64,
}

/// Subpixel steps of OpenCV's remap tables (`INTER_BITS = 5`).
const SUBPIXEL: f64 = 32.0;
/// Fixed-point weight bits (`INTER_REMAP_COEF_BITS = 15`).
const COEF_BITS: u32 = 15;

/// Resamples `rect` of `image` into `out` (3 × side × side, NCHW, RGB, /255).
pub fn warp_into(
    image: &RgbView<'_>,
    rect: PixelRect,
    side: usize,
    border: Border,
    out: &mut [f32],
) {
    assert_eq!(out.len(), 3 * side * side, "crop buffer size");
    // cv::RotatedRect::points in f32: b = cos/2, a = sin/2.
    let (cx, cy, w, h) = (rect.cx as f32, rect.cy as f32, rect.w as f32, rect.h as f32);
    let angle = f64::from(rect.rotation.to_degrees() as f32).to_radians();
    let b = angle.cos() as f32 * 0.5;
    let a = angle.sin() as f32 * 0.5;
    let bottom_left = [cx - a * h - b * w, cy + b * h - a * w];
    let top_left = [cx + a * h - b * w, cy - b * h - a * w];
    let top_right = [2.0 * cx - bottom_left[0], 2.0 * cy - bottom_left[1]];
    // dst (0,0) ↔ top left, (side,0) ↔ top right, (0,side) ↔ bottom left.
    let o = top_left.map(f64::from);
    let s = side as f64;
    let du = [
        (f64::from(top_right[0]) - o[0]) / s,
        (f64::from(top_right[1]) - o[1]) / s,
    ];
    let dv = [
        (f64::from(bottom_left[0]) - o[0]) / s,
        (f64::from(bottom_left[1]) - o[1]) / s,
    ];
    let plane = side * side;
    let (iw, ih) = (image.width as i64, image.height as i64);
    let fetch = |x: i64, y: i64| -> [u8; 3] {
        match border {
            Border::Zero => {
                if x < 0 || y < 0 || x >= iw || y >= ih {
                    [0; 3]
                } else {
                    image.pixel(x, y)
                }
            }
            Border::Replicate => image.pixel(x.clamp(0, iw - 1), y.clamp(0, ih - 1)),
        }
    };
    let (r_plane, rest) = out.split_at_mut(plane);
    let (g_plane, b_plane) = rest.split_at_mut(plane);
    let px = image.pixels;
    let stride = image.stride;
    for v in 0..side {
        let (vx, vy) = (dv[0] * v as f64, dv[1] * v as f64);
        for u in 0..side {
            let sx = o[0] + du[0] * u as f64 + vx;
            let sy = o[1] + du[1] * u as f64 + vy;
            let fx = round_to_int(sx * SUBPIXEL);
            let fy = round_to_int(sy * SUBPIXEL);
            let (x0, y0) = (fx >> 5, fy >> 5);
            let (ax, ay) = ((fx & 31) as i32, (fy & 31) as i32);
            // OpenCV's weights are these ×32 (15 bits in all): exact in
            // integers, so (Σ p·w·32 + 2^14) >> 15 = (Σ p·w + 2^9) >> 10.
            let w00 = (32 - ax) * (32 - ay);
            let w01 = ax * (32 - ay);
            let w10 = (32 - ax) * ay;
            let w11 = ax * ay;
            let i = v * side + u;
            let rgb = if x0 >= 0 && y0 >= 0 && x0 + 1 < iw && y0 + 1 < ih {
                let top = y0 as usize * stride + 3 * x0 as usize;
                let bottom = top + stride;
                let t: &[u8; 6] = px[top..top + 6].try_into().expect("6 bytes");
                let b: &[u8; 6] = px[bottom..bottom + 6].try_into().expect("6 bytes");
                mix(
                    [t[0], t[1], t[2]],
                    [t[3], t[4], t[5]],
                    [b[0], b[1], b[2]],
                    [b[3], b[4], b[5]],
                    [w00, w01, w10, w11],
                )
            } else {
                mix(
                    fetch(x0, y0),
                    fetch(x0 + 1, y0),
                    fetch(x0, y0 + 1),
                    fetch(x0 + 1, y0 + 1),
                    [w00, w01, w10, w11],
                )
            };
            r_plane[i] = UNIT[rgb[0] as usize];
            g_plane[i] = UNIT[rgb[1] as usize];
            b_plane[i] = UNIT[rgb[2] as usize];
        }
    }
}

/// Bilinear mix of four pixels with OpenCV's weights (÷32, 10 bits): each
/// channel (Σ p·w + 2^9) >> 10, which is ≤ 255 since the weights sum to 1024.
#[inline(always)]
fn mix(p00: [u8; 3], p01: [u8; 3], p10: [u8; 3], p11: [u8; 3], w: [i32; 4]) -> [u8; 3] {
    let c = |k: usize| {
        let acc = i32::from(p00[k]) * w[0]
            + i32::from(p01[k]) * w[1]
            + i32::from(p10[k]) * w[2]
            + i32::from(p11[k]) * w[3];
        ((acc + (1 << (COEF_BITS - 6))) >> (COEF_BITS - 5)) as u8
    };
    [c(0), c(1), c(2)]
}

/// Rounds to the nearest integer, ties to even (OpenCV's `cvRound`), as
/// `f64::round_ties_even` does — but that is a library call on baseline
/// x86-64 (no SSE4.1 `roundsd`), half the crop's time. Adding and taking
/// away 1.5 · 2^52 makes the FPU round (nearest, ties to even) exactly the
/// same way for any |x| < 2^51.
#[inline(always)]
fn round_half_even(x: f64) -> f64 {
    const MAGIC: f64 = 6_755_399_441_055_744.0;
    if x.abs() < 2_251_799_813_685_248.0 {
        (x + MAGIC) - MAGIC
    } else {
        x.round_ties_even()
    }
}

/// [`round_half_even`] as an integer: for |x| < 2^31 the low 32 bits of
/// x + 1.5 · 2^52 are the rounded value in two's complement, which saves the
/// subtraction and a saturating conversion per coordinate.
#[inline(always)]
fn round_to_int(x: f64) -> i64 {
    const MAGIC: f64 = 6_755_399_441_055_744.0;
    if x.abs() < 2_147_483_648.0 {
        i64::from((x + MAGIC).to_bits() as u32 as i32)
    } else {
        round_half_even(x) as i64
    }
}

/// `UNIT[v] = v / 255`: the model input of a grey level.
static UNIT: [f32; 256] = {
    let mut t = [0.0f32; 256];
    let mut v = 0;
    while v < 256 {
        t[v] = v as f32 / 255.0;
        v += 1;
    }
    t
};

/// The palm detector's input: the whole frame letterboxed into a square
/// (zeros above and below, or left and right) and resampled to `side`.
/// Returns the padding per side as fractions of the square (pad_x, pad_y),
/// which the detections are corrected by.
pub fn letterbox_into(image: &RgbView<'_>, side: usize, out: &mut [f32]) -> [f64; 2] {
    let (w, h) = (image.width as f64, image.height as f64);
    let square = w.max(h);
    let rect = PixelRect {
        cx: w / 2.0,
        cy: h / 2.0,
        w: square,
        h: square,
        rotation: 0.0,
    };
    warp_into(image, rect, side, Border::Zero, out);
    [(1.0 - w / square) / 2.0, (1.0 - h / square) / 2.0]
}

#[cfg(test)]
pub(crate) fn round_half_even_for_tests(x: f64) -> f64 {
    round_half_even(x)
}

#[cfg(test)]
pub(crate) fn round_to_int_for_tests(x: f64) -> i64 {
    round_to_int(x)
}
