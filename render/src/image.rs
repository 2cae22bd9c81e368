//! PNG output of frames, depth and masks, and labelled contact sheets.

use std::fs::File;
use std::path::Path;

use crate::error::RenderError;
use crate::provenance::ViewRecord;
use crate::renderer::Frame;

fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> RenderError + '_ {
    move |source| RenderError::Io { path: path.to_path_buf(), source }
}

/// Writes `bytes` to `path`, creating missing parent directories, but never through a symbolic
/// link at `path` itself: an output directory someone else prepared must not redirect a view
/// onto another file.
fn write_file(path: &Path, bytes: &[u8]) -> Result<(), RenderError> {
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(io_err(dir))?;
    }
    if std::fs::symlink_metadata(path).is_ok_and(|m| m.file_type().is_symlink()) {
        return Err(RenderError::Io {
            path: path.to_path_buf(),
            source: std::io::Error::other(
                "it is a symbolic link; roep does not write through links (remove it or choose another directory)",
            ),
        });
    }
    let mut options = std::fs::OpenOptions::new();
    options.write(true).create(true).truncate(true);
    #[cfg(unix)]
    {
        // Closes the window between the check above and the open.
        use std::os::unix::fs::OpenOptionsExt;
        options.custom_flags(libc::O_NOFOLLOW);
    }
    let mut f = options.open(path).map_err(io_err(path))?;
    std::io::Write::write_all(&mut f, bytes).map_err(io_err(path))
}

fn png_err(path: &Path) -> impl FnOnce(png::EncodingError) -> RenderError + '_ {
    move |e| RenderError::Png { path: path.to_path_buf(), reason: e.to_string() }
}

/// Encodes an image to PNG bytes; `fast` trades size for speed (the dataset writer).
pub fn encode_png(
    width: u32,
    height: u32,
    color: png::ColorType,
    depth: png::BitDepth,
    data: &[u8],
    fast: bool,
) -> Result<Vec<u8>, png::EncodingError> {
    encode_png_with(width, height, color, depth, data, fast, None)
}

/// An RGB image with its view record (scene and camera) in a `tEXt` chunk.
pub fn encode_rgb_view(width: u32, height: u32, rgb: &[u8], record: &ViewRecord, fast: bool) -> Result<Vec<u8>, png::EncodingError> {
    encode_png_with(width, height, png::ColorType::Rgb, png::BitDepth::Eight, rgb, fast, Some(record))
}

/// [`write_rgb`] with the view record.
pub fn write_rgb_view(path: &Path, width: u32, height: u32, rgb: &[u8], record: &ViewRecord) -> Result<(), RenderError> {
    let bytes = encode_rgb_view(width, height, rgb, record, false).map_err(png_err(path))?;
    write_file(path, &bytes)
}

fn encode_png_with(
    width: u32,
    height: u32,
    color: png::ColorType,
    depth: png::BitDepth,
    data: &[u8],
    fast: bool,
    record: Option<&ViewRecord>,
) -> Result<Vec<u8>, png::EncodingError> {
    let mut out = Vec::with_capacity(data.len() / 2 + 1024);
    {
        let mut enc = png::Encoder::new(&mut out, width, height);
        if let Some(r) = record {
            enc.add_text_chunk(crate::provenance::KEYWORD.to_string(), r.to_json())?;
        }
        enc.set_color(color);
        enc.set_depth(depth);
        enc.set_compression(if fast { png::Compression::Fastest } else { png::Compression::Balanced });
        if fast {
            enc.set_filter(png::Filter::Sub);
        }
        let mut w = enc.write_header()?;
        w.write_image_data(data)?;
        w.finish()?;
    }
    Ok(out)
}

fn write_png(path: &Path, width: u32, height: u32, color: png::ColorType, depth: png::BitDepth, data: &[u8]) -> Result<(), RenderError> {
    let bytes = encode_png(width, height, color, depth, data, false).map_err(png_err(path))?;
    write_file(path, &bytes)
}

/// An 8-bit RGB PNG.
pub fn write_rgb(path: &Path, width: u32, height: u32, rgb: &[u8]) -> Result<(), RenderError> {
    write_png(path, width, height, png::ColorType::Rgb, png::BitDepth::Eight, rgb)
}

/// Depth as a 16-bit grey PNG in millimetres (0 where nothing was drawn, saturating at 65.535 m).
pub fn write_depth_mm(path: &Path, frame: &Frame) -> Result<(), RenderError> {
    let mut data = Vec::with_capacity(2 * frame.depth.len());
    for &d in &frame.depth {
        let mm = (d * 1000.0).round().clamp(0.0, u16::MAX as f32) as u16;
        data.extend_from_slice(&mm.to_be_bytes());
    }
    write_png(path, frame.width, frame.height, png::ColorType::Grayscale, png::BitDepth::Sixteen, &data)
}

/// The instance mask as an 8-bit grey PNG whose value is the scene object index + 1
/// (0: table, room, background), saturating at 255.
pub fn write_mask(path: &Path, frame: &Frame) -> Result<(), RenderError> {
    let data: Vec<u8> = frame.mask.iter().map(|&m| m.min(255) as u8).collect();
    write_png(path, frame.width, frame.height, png::ColorType::Grayscale, png::BitDepth::Eight, &data)
}

/// Reads an 8-bit RGB PNG (golden images).
pub fn read_rgb(path: &Path) -> Result<(u32, u32, Vec<u8>), RenderError> {
    let perr = |e: png::DecodingError| RenderError::Png { path: path.to_path_buf(), reason: e.to_string() };
    let file = File::open(path).map_err(io_err(path))?;
    let mut dec = png::Decoder::new(std::io::BufReader::new(file));
    dec.set_transformations(png::Transformations::EXPAND);
    let mut reader = dec.read_info().map_err(perr)?;
    let mut buf = vec![0; reader.output_buffer_size().unwrap_or(0)];
    let info = reader.next_frame(&mut buf).map_err(perr)?;
    if info.color_type != png::ColorType::Rgb || info.bit_depth != png::BitDepth::Eight {
        return Err(RenderError::Png {
            path: path.to_path_buf(),
            reason: format!("expected 8-bit RGB, found {:?} {:?}", info.color_type, info.bit_depth),
        });
    }
    buf.truncate(info.buffer_size());
    Ok((info.width, info.height, buf))
}

/// An RGB canvas for contact sheets.
pub struct Canvas {
    /// Canvas width in pixels.
    pub width: u32,
    /// Canvas height in pixels.
    pub height: u32,
    /// Row-major RGB, 3 bytes per pixel, top row first.
    pub rgb: Vec<u8>,
}

impl Canvas {
    /// A `width` x `height` canvas filled with the colour `fill`.
    pub fn new(width: u32, height: u32, fill: [u8; 3]) -> Self {
        let mut rgb = Vec::with_capacity((3 * width * height) as usize);
        for _ in 0..width * height {
            rgb.extend_from_slice(&fill);
        }
        Canvas { width, height, rgb }
    }

    /// Sets the pixel at column `x`, row `y` to colour `c`; pixels outside the canvas are ignored.
    pub fn put(&mut self, x: u32, y: u32, c: [u8; 3]) {
        if x < self.width && y < self.height {
            let i = 3 * (y * self.width + x) as usize;
            self.rgb[i..i + 3].copy_from_slice(&c);
        }
    }

    /// Copies an RGB image with its top-left corner at (x, y).
    pub fn blit(&mut self, x: u32, y: u32, width: u32, height: u32, rgb: &[u8]) {
        for j in 0..height {
            for i in 0..width {
                let s = 3 * (j * width + i) as usize;
                self.put(x + i, y + j, [rgb[s], rgb[s + 1], rgb[s + 2]]);
            }
        }
    }

    /// Fills the `w` x `h` rectangle with its top-left corner at (x, y) with colour `c`, clipped to the canvas.
    pub fn fill_rect(&mut self, x: u32, y: u32, w: u32, h: u32, c: [u8; 3]) {
        for j in y..y + h {
            for i in x..x + w {
                self.put(i, j, c);
            }
        }
    }

    /// Draws ASCII text with the 8x8 public-domain font, scaled by `scale`.
    pub fn text(&mut self, x: u32, y: u32, s: &str, scale: u32, c: [u8; 3]) {
        use font8x8::legacy::BASIC_LEGACY;
        let mut cx = x;
        for ch in s.chars() {
            let glyph = BASIC_LEGACY.get(ch as usize).copied().unwrap_or(BASIC_LEGACY[b'?' as usize]);
            for (row, bits) in glyph.iter().enumerate() {
                for col in 0..8 {
                    if bits & (1 << col) != 0 {
                        self.fill_rect(cx + col * scale, y + row as u32 * scale, scale, scale, c);
                    }
                }
            }
            cx += 8 * scale;
        }
    }

    /// Writes the canvas to `path` as an 8-bit RGB PNG, creating missing parent directories.
    pub fn save(&self, path: &Path) -> Result<(), RenderError> {
        write_rgb(path, self.width, self.height, &self.rgb)
    }
}

/// A grid of labelled tiles, `cols` across; every tile has the size of the first.
pub fn contact_sheet(tiles: &[(String, Frame)], cols: u32, title: &str) -> Canvas {
    let (tw, th) = tiles.first().map(|(_, f)| (f.width, f.height)).unwrap_or((1, 1));
    let cols = cols.max(1);
    let rows = (tiles.len() as u32).div_ceil(cols).max(1);
    let (pad, label) = (4u32, 12u32);
    let head = 16;
    let mut c = Canvas::new(cols * (tw + pad) + pad, head + rows * (th + label + pad) + pad, [24, 24, 28]);
    c.text(pad, 4, title, 1, [235, 235, 235]);
    for (k, (name, f)) in tiles.iter().enumerate() {
        let (col, row) = (k as u32 % cols, k as u32 / cols);
        let x = pad + col * (tw + pad);
        let y = head + row * (th + label + pad);
        c.text(x, y + 2, name, 1, [220, 220, 160]);
        c.blit(x, y + label, f.width.min(tw), f.height.min(th), &f.rgb);
    }
    c
}

#[cfg(test)]
mod tests {
    use super::*;

    #[cfg(unix)]
    #[test]
    fn a_view_is_never_written_through_a_symbolic_link() {
        let dir = std::env::temp_dir().join(format!("roep-nofollow-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let victim = dir.join("victim.txt");
        std::fs::write(&victim, "keep me").unwrap();
        let link = dir.join("view.png");
        std::fs::remove_file(&link).ok();
        std::os::unix::fs::symlink(&victim, &link).unwrap();
        let e = write_rgb(&link, 1, 1, &[1, 2, 3]).unwrap_err().to_string();
        assert!(e.contains("symbolic link"), "{e}");
        assert_eq!(std::fs::read_to_string(&victim).unwrap(), "keep me");
        std::fs::remove_dir_all(&dir).ok();
    }
}
