//! An RGB8 image, row-major, as the robot's camera or the renderer hands it over.

use std::path::Path;

use crate::detection::BBox;
use crate::error::VisionError;

/// An 8-bit RGB image: `data[3 * (y * width + x) + c]`, origin top-left.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RgbImage {
    width: u32,
    height: u32,
    data: Vec<u8>,
}

/// The widest and tallest image read from a file (the camera's is 256; datasets stay far below).
pub const MAX_SIDE: u32 = 4096;
/// The most memory decoding one image file may take.
pub const MAX_DECODE_BYTES: u64 = 128 << 20;

impl RgbImage {
    /// An image from raw RGB8 bytes; the length must be exactly `3 * width * height`.
    pub fn new(width: u32, height: u32, data: Vec<u8>) -> Result<Self, VisionError> {
        if width == 0 || height == 0 {
            return Err(VisionError::Image {
                what: "size".into(),
                expected: "width and height of at least 1 pixel".into(),
                found: format!("{width}x{height}"),
            });
        }
        let want = 3 * width as usize * height as usize;
        if data.len() != want {
            return Err(VisionError::Image {
                what: "buffer length".into(),
                expected: format!("{want} bytes (3 * {width} * {height}, RGB8)"),
                found: format!("{} bytes", data.len()),
            });
        }
        Ok(RgbImage { width, height, data })
    }

    /// An image with every pixel set to `rgb`.
    pub fn filled(width: u32, height: u32, rgb: [u8; 3]) -> Result<Self, VisionError> {
        let n = width as usize * height as usize;
        RgbImage::new(width, height, rgb.iter().copied().cycle().take(3 * n).collect())
    }

    /// An image whose pixel (x, y) is `f(x, y)`.
    pub fn from_fn(width: u32, height: u32, mut f: impl FnMut(u32, u32) -> [u8; 3]) -> Result<Self, VisionError> {
        let mut data = Vec::with_capacity(3 * width as usize * height as usize);
        for y in 0..height {
            for x in 0..width {
                data.extend_from_slice(&f(x, y));
            }
        }
        RgbImage::new(width, height, data)
    }

    /// Width in pixels.
    pub fn width(&self) -> u32 {
        self.width
    }
    /// Height in pixels.
    pub fn height(&self) -> u32 {
        self.height
    }
    /// The RGB8 bytes, row-major.
    pub fn data(&self) -> &[u8] {
        &self.data
    }
    /// The RGB8 bytes, row-major, without copying.
    pub fn into_raw(self) -> Vec<u8> {
        self.data
    }

    /// The pixel at (x, y), or `None` outside the image.
    pub fn pixel(&self, x: u32, y: u32) -> Option<[u8; 3]> {
        if x >= self.width || y >= self.height {
            return None;
        }
        let i = 3 * (y as usize * self.width as usize + x as usize);
        Some([self.data[i], self.data[i + 1], self.data[i + 2]])
    }

    /// Sets the pixel at (x, y); points outside the image are ignored, so drawing can clip.
    pub fn put_pixel(&mut self, x: i64, y: i64, rgb: [u8; 3]) {
        if x < 0 || y < 0 || x >= self.width as i64 || y >= self.height as i64 {
            return;
        }
        let i = 3 * (y as usize * self.width as usize + x as usize);
        self.data[i..i + 3].copy_from_slice(&rgb);
    }

    /// Draws the outline of `bbox` (pixels), `thickness` pixels wide, clipped to the image.
    pub fn draw_box(&mut self, bbox: &BBox, rgb: [u8; 3], thickness: u32) {
        let (x0, y0) = (bbox.x0.floor() as i64, bbox.y0.floor() as i64);
        let (x1, y1) = (bbox.x1.ceil() as i64 - 1, bbox.y1.ceil() as i64 - 1);
        for t in 0..thickness as i64 {
            for x in x0..=x1 {
                self.put_pixel(x, y0 + t, rgb);
                self.put_pixel(x, y1 - t, rgb);
            }
            for y in y0..=y1 {
                self.put_pixel(x0 + t, y, rgb);
                self.put_pixel(x1 - t, y, rgb);
            }
        }
    }

    /// Reads a PNG (or any format the `image` crate was built with); alpha and grey are converted to RGB8.
    pub fn load(path: impl AsRef<Path>) -> Result<Self, VisionError> {
        let path = path.as_ref();
        if !path.is_file() {
            return Err(VisionError::ImageFile { path: path.to_path_buf(), reason: "no such file (expected an RGB PNG image)".into() });
        }
        let bad = |reason: String| VisionError::ImageFile { path: path.to_path_buf(), reason };
        let reader = image::ImageReader::open(path)
            .and_then(|r| r.with_guessed_format())
            .map_err(|e| bad(format!("cannot read it ({e}); expected a PNG file")))?;
        // The header's size is checked before a single pixel is decoded: a 10000x10000 PNG of a
        // few kilobytes must not cost hundreds of megabytes.
        let mut reader = reader;
        let mut limits = image::Limits::default();
        limits.max_image_width = Some(MAX_SIDE);
        limits.max_image_height = Some(MAX_SIDE);
        limits.max_alloc = Some(MAX_DECODE_BYTES);
        reader.limits(limits);
        let img = reader
            .decode()
            .map_err(|e| bad(format!("cannot decode it as an image ({e}); expected a PNG file of at most {MAX_SIDE}x{MAX_SIDE} pixels")))?;
        let rgb = img.to_rgb8();
        let (w, h) = rgb.dimensions();
        RgbImage::new(w, h, rgb.into_raw())
    }

    /// Writes the image as PNG.
    pub fn save_png(&self, path: impl AsRef<Path>) -> Result<(), VisionError> {
        let path = path.as_ref();
        image::save_buffer_with_format(path, &self.data, self.width, self.height, image::ExtendedColorType::Rgb8, image::ImageFormat::Png)
            .map_err(|e| VisionError::ImageFile { path: path.to_path_buf(), reason: format!("cannot write PNG: {e}") })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn constructor_rejects_wrong_buffer_length_and_empty_size() {
        let err = RgbImage::new(2, 2, vec![0; 11]).unwrap_err().to_string();
        assert!(err.contains("12 bytes") && err.contains("11 bytes"), "{err}");
        assert!(RgbImage::new(0, 5, vec![]).is_err());
        assert!(RgbImage::new(2, 2, vec![0; 12]).is_ok());
    }

    #[test]
    fn a_huge_png_is_refused_from_its_header() {
        // A PNG header claiming 10000x10000 grey pixels (such a file compresses to a few
        // kilobytes; decoded as RGB it would take 300 MB).
        let chunk = |kind: &[u8], data: &[u8]| {
            let mut crc = flate2::Crc::new();
            crc.update(kind);
            crc.update(data);
            [&(data.len() as u32).to_be_bytes()[..], kind, data, &crc.sum().to_be_bytes()].concat()
        };
        let mut ihdr = Vec::new();
        ihdr.extend_from_slice(&10_000u32.to_be_bytes());
        ihdr.extend_from_slice(&10_000u32.to_be_bytes());
        ihdr.extend_from_slice(&[8, 0, 0, 0, 0]);
        let png = [&b"\x89PNG\r\n\x1a\n"[..], &chunk(b"IHDR", &ihdr), &chunk(b"IEND", &[])].concat();
        let dir = std::env::temp_dir().join(format!("roep-vision-huge-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("huge.png");
        std::fs::write(&path, png).unwrap();
        let e = RgbImage::load(&path).unwrap_err().to_string();
        std::fs::remove_dir_all(&dir).ok();
        assert!(e.contains("huge.png") && e.contains("4096x4096"), "{e}");
    }

    #[test]
    fn png_round_trip_keeps_every_pixel() {
        let img = RgbImage::from_fn(7, 5, |x, y| [x as u8 * 30, y as u8 * 40, (x * y) as u8]).unwrap();
        let path = std::env::temp_dir().join(format!("roep-vision-rt-{}.png", std::process::id()));
        img.save_png(&path).unwrap();
        let back = RgbImage::load(&path).unwrap();
        std::fs::remove_file(&path).ok();
        assert_eq!(back, img);
    }

    #[test]
    fn loading_a_missing_or_non_image_file_is_an_error_naming_the_path() {
        let err = RgbImage::load("/nonexistent/view.png").unwrap_err().to_string();
        assert!(err.contains("/nonexistent/view.png"), "{err}");
        let path = std::env::temp_dir().join(format!("roep-vision-bad-{}.png", std::process::id()));
        std::fs::write(&path, b"not a png").unwrap();
        let err = RgbImage::load(&path).unwrap_err().to_string();
        std::fs::remove_file(&path).ok();
        assert!(err.contains("cannot decode"), "{err}");
    }

    #[test]
    fn draw_box_marks_the_outline_and_clips_outside() {
        let mut img = RgbImage::filled(10, 10, [0, 0, 0]).unwrap();
        img.draw_box(&BBox::from_corners(2.0, 2.0, 6.0, 6.0), [255, 0, 0], 1);
        img.draw_box(&BBox::from_corners(-5.0, -5.0, 20.0, 20.0), [0, 255, 0], 1);
        assert_eq!(img.pixel(2, 4), Some([255, 0, 0]));
        assert_eq!(img.pixel(5, 5), Some([255, 0, 0]));
        assert_eq!(img.pixel(4, 4), Some([0, 0, 0]));
        assert_eq!(img.pixel(6, 6), Some([0, 0, 0]));
    }

    proptest::proptest! {
        /// A real PNG with bytes changed or cut: an image within the size limits or an error
        /// naming the file, never a panic.
        #[test]
        fn mutated_pngs_are_images_or_errors(flips in proptest::collection::vec((0usize..4096, proptest::num::u8::ANY), 0..6), cut in proptest::option::of(0usize..4096)) {
            let img = RgbImage::from_fn(31, 17, |x, y| [x as u8 * 8, y as u8 * 15, 7]).unwrap();
            let dir = std::env::temp_dir().join(format!("roep-png-fuzz-{}-{:?}", std::process::id(), std::thread::current().id()));
            std::fs::create_dir_all(&dir).unwrap();
            let path = dir.join("f.png");
            img.save_png(&path).unwrap();
            let mut bytes = std::fs::read(&path).unwrap();
            for (at, b) in flips {
                let n = bytes.len();
                bytes[at % n] = b;
            }
            if let Some(c) = cut {
                bytes.truncate(c.min(bytes.len()));
            }
            std::fs::write(&path, &bytes).unwrap();
            match RgbImage::load(&path) {
                Ok(back) => proptest::prop_assert!(back.width <= MAX_SIDE && back.height <= MAX_SIDE),
                Err(e) => proptest::prop_assert!(e.to_string().contains("f.png")),
            }
        }
    }
}
