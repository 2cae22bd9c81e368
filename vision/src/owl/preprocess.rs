//! Image -> `pixel_values`: pad to a square, resize, normalise with CLIP's mean and std.
//!
//! The image is padded at the bottom and right with mid grey (as OWLv2's processor does) so
//! its aspect ratio survives, then resized bilinearly to the model's side. Predicted boxes are
//! fractions of that padded square, which [`Letterbox::to_pixels`] undoes.

use crate::detection::BBox;
use crate::image::RgbImage;

/// CLIP's per-channel RGB mean, in 0..1, subtracted before dividing by [`CLIP_STD`].
pub const CLIP_MEAN: [f32; 3] = [0.481_454_66, 0.457_827_5, 0.408_210_73];
/// CLIP's per-channel RGB standard deviation, in 0..1.
pub const CLIP_STD: [f32; 3] = [0.268_629_5, 0.261_302_6, 0.275_777_1];
/// Padding value before normalisation, in 0..1.
const PAD: f32 = 0.5;

/// How an original image maps into the model's square input.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Letterbox {
    /// Width and height of the original image, pixels.
    pub width: u32,
    /// Height of the original image, pixels.
    pub height: u32,
    /// Side of the padded square, in original pixels (`max(width, height)`).
    pub side: u32,
}

impl Letterbox {
    /// The mapping for a `width` x `height` image padded to a square of side `max(width, height)`.
    pub fn new(width: u32, height: u32) -> Self {
        Letterbox { width, height, side: width.max(height) }
    }

    /// A box predicted as (cx, cy, w, h) in fractions of the model input -> pixel corners in the
    /// original image, clipped to it.
    pub fn to_pixels(&self, cx: f32, cy: f32, w: f32, h: f32) -> BBox {
        let s = self.side as f32;
        let (wf, hf) = (self.width as f32, self.height as f32);
        let clip = |v: f32, hi: f32| v.clamp(0.0, hi);
        BBox::from_corners(
            clip((cx - 0.5 * w) * s, wf),
            clip((cy - 0.5 * h) * s, hf),
            clip((cx + 0.5 * w) * s, wf),
            clip((cy + 0.5 * h) * s, hf),
        )
    }
}

/// `pixel_values` for one image, CHW float32 of `size` x `size`, and the mapping back.
pub fn pixel_values(image: &RgbImage, size: u32) -> (Vec<f32>, Letterbox) {
    let lb = Letterbox::new(image.width(), image.height());
    let n = size as usize;
    let mut out = vec![0f32; 3 * n * n];
    let scale = lb.side as f32 / size as f32;
    let (w, h) = (image.width() as usize, image.height() as usize);
    let side = lb.side as usize;
    let data = image.data();
    // Per output column (and row): the two source indices, the weight of the second, and
    // whether each lies inside the image (else it is padding). Pixel centres are aligned.
    let taps = |limit: usize| -> Vec<(usize, usize, f32, bool, bool)> {
        (0..n)
            .map(|u| {
                let s = ((u as f32 + 0.5) * scale - 0.5).clamp(0.0, (side - 1) as f32);
                let i0 = s.floor() as usize;
                let i1 = (i0 + 1).min(side - 1);
                (i0, i1, s - i0 as f32, i0 < limit, i1 < limit)
            })
            .collect()
    };
    let (cols, rows) = (taps(w), taps(h));
    let pad = PAD * 255.0;
    // Separable: each source row is resampled horizontally once (3 channels interleaved), then
    // every output row blends two of those rows. The same operations in the same order as the
    // direct four-tap formula, so the same numbers, at a fraction of the work.
    let horizontal = |y: Option<usize>| -> Vec<f32> {
        let mut r = Vec::with_capacity(3 * n);
        for &(x0, x1, fx, x0_in, x1_in) in &cols {
            for c in 0..3 {
                let at = |x: usize, inside: bool| match y {
                    Some(y) if inside => data[3 * (y * w + x) + c] as f32,
                    _ => pad,
                };
                r.push(at(x0, x0_in) * (1.0 - fx) + at(x1, x1_in) * fx);
            }
        }
        r
    };
    let pad_row = horizontal(None);
    // Only the source rows some output row reads (all of them when enlarging).
    let mut needed = vec![false; h];
    for &(y0, y1, _, y0_in, y1_in) in &rows {
        for (y, inside) in [(y0, y0_in), (y1, y1_in)] {
            if inside {
                needed[y] = true;
            }
        }
    }
    let resampled: Vec<Option<Vec<f32>>> = (0..h).map(|y| needed[y].then(|| horizontal(Some(y)))).collect();
    let row = |y: usize, inside: bool| -> &[f32] {
        match resampled.get(y) {
            Some(Some(r)) if inside => r,
            _ => &pad_row,
        }
    };
    // (v / 255 - mean) / std as one multiply-add per value.
    let gain: [f32; 3] = std::array::from_fn(|c| 1.0 / (255.0 * CLIP_STD[c]));
    let bias: [f32; 3] = std::array::from_fn(|c| -CLIP_MEAN[c] / CLIP_STD[c]);
    for (v, &(y0, y1, fy, y0_in, y1_in)) in rows.iter().enumerate() {
        let (top, bottom) = (row(y0, y0_in), row(y1, y1_in));
        for c in 0..3 {
            let plane = &mut out[c * n * n + v * n..c * n * n + (v + 1) * n];
            for (u, o) in plane.iter_mut().enumerate() {
                let p = top[3 * u + c] * (1.0 - fy) + bottom[3 * u + c] * fy;
                *o = p * gain[c] + bias[c];
            }
        }
    }
    (out, lb)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_image_of_the_model_size_is_only_normalised() {
        let img = RgbImage::from_fn(4, 4, |x, y| [(x * 60) as u8, (y * 60) as u8, 200]).unwrap();
        let (px, lb) = pixel_values(&img, 4);
        assert_eq!(lb.side, 4);
        let at = |c: usize, y: usize, x: usize| px[c * 16 + y * 4 + x];
        assert!((at(0, 2, 3) - (180.0 / 255.0 - CLIP_MEAN[0]) / CLIP_STD[0]).abs() < 1e-6);
        assert!((at(1, 2, 3) - (120.0 / 255.0 - CLIP_MEAN[1]) / CLIP_STD[1]).abs() < 1e-6);
        assert!((at(2, 0, 0) - (200.0 / 255.0 - CLIP_MEAN[2]) / CLIP_STD[2]).abs() < 1e-6);
    }

    /// The four-tap formula, written out directly.
    fn direct(image: &RgbImage, size: u32) -> Vec<f32> {
        let lb = Letterbox::new(image.width(), image.height());
        let n = size as usize;
        let (w, h, side) = (image.width() as usize, image.height() as usize, lb.side as usize);
        let scale = lb.side as f32 / size as f32;
        let tap = |u: usize| {
            let s = ((u as f32 + 0.5) * scale - 0.5).clamp(0.0, (side - 1) as f32);
            let i0 = s.floor() as usize;
            (i0, (i0 + 1).min(side - 1), s - i0 as f32)
        };
        let px = |x: usize, y: usize, c: usize| if x < w && y < h { image.data()[3 * (y * w + x) + c] as f32 } else { PAD * 255.0 };
        let mut out = vec![0f32; 3 * n * n];
        for v in 0..n {
            let (y0, y1, fy) = tap(v);
            for u in 0..n {
                let (x0, x1, fx) = tap(u);
                for c in 0..3 {
                    let top = px(x0, y0, c) * (1.0 - fx) + px(x1, y0, c) * fx;
                    let bottom = px(x0, y1, c) * (1.0 - fx) + px(x1, y1, c) * fx;
                    let p = top * (1.0 - fy) + bottom * fy;
                    out[c * n * n + v * n + u] = p * (1.0 / (255.0 * CLIP_STD[c])) + (-CLIP_MEAN[c] / CLIP_STD[c]);
                }
            }
        }
        out
    }

    #[test]
    fn the_separable_resize_gives_the_direct_formulas_numbers() {
        for (w, h, size) in [(256, 256, 768), (64, 40, 96), (50, 90, 32), (7, 3, 5), (1, 1, 4)] {
            let img = RgbImage::from_fn(w, h, |x, y| [(x * 37 + y) as u8, (y * 11) as u8, (x ^ y) as u8]).unwrap();
            assert_eq!(pixel_values(&img, size).0, direct(&img, size), "{w}x{h} -> {size}");
        }
    }

    #[test]
    fn a_wide_image_is_padded_below_with_grey() {
        // 8x4 white image -> 8x8 square, resized to 4x4: top half white, bottom half grey.
        let img = RgbImage::filled(8, 4, [255, 255, 255]).unwrap();
        let (px, lb) = pixel_values(&img, 4);
        assert_eq!((lb.width, lb.height, lb.side), (8, 4, 8));
        let white = (1.0 - CLIP_MEAN[0]) / CLIP_STD[0];
        let grey = (PAD - CLIP_MEAN[0]) / CLIP_STD[0];
        assert!((px[0] - white).abs() < 1e-5, "{}", px[0]);
        assert!((px[3 * 4 + 2] - grey).abs() < 1e-5, "{}", px[14]);
    }

    #[test]
    fn boxes_map_back_through_the_padding_and_are_clipped() {
        let lb = Letterbox::new(640, 480); // padded square of 640
        let b = lb.to_pixels(0.5, 0.25, 0.25, 0.125);
        assert_eq!(b, BBox::from_corners(240.0, 120.0, 400.0, 200.0));
        // A box reaching into the padding stops at the image's bottom edge.
        let b = lb.to_pixels(0.5, 0.75, 0.5, 0.5);
        assert_eq!(b, BBox::from_corners(160.0, 320.0, 480.0, 480.0));
    }
}
