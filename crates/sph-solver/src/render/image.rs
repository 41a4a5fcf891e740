//! Images: linear RGB in, 8-bit sRGB PNG out (the `png` crate), animated PNG, and the PSNR that
//! the tests compare images by.

use std::io::BufWriter;
use std::path::{Path, PathBuf};

use super::RenderError;
use crate::io::atomic;

/// An 8-bit sRGB image, row-major, top row first.
#[derive(Debug, Clone, PartialEq)]
pub struct Image {
    pub width: u32,
    pub height: u32,
    /// RGB, 3 bytes per pixel.
    pub rgb: Vec<u8>,
}

/// The sRGB encoding of a linear value in [0, 1] (IEC 61966-2-1), to 8 bits.
fn encode(linear: f64) -> u8 {
    let c = linear.clamp(0.0, 1.0);
    let s = if c <= 0.0031308 { 12.92 * c } else { 1.055 * c.powf(1.0 / 2.4) - 0.055 };
    (s * 255.0 + 0.5).floor() as u8
}

impl Image {
    /// The image of linear RGB pixels.
    pub fn from_linear(width: u32, height: u32, pixels: &[[f64; 3]]) -> Image {
        Image { width, height, rgb: pixels.iter().flat_map(|p| p.map(encode)).collect() }
    }

    /// Writes the image as a PNG file with a filter chosen per row, compressed as asked: hard
    /// (`Best`) for the runner's plots, which with the encoder's defaults were ~300 KB
    /// (reports/pair-batch/step-time.png: 297 KB) and with these 50 KB; fast for rendered frames
    /// (`render::FRAME_COMPRESSION`).
    pub fn write_png(&self, path: &Path, compression: png::Compression) -> Result<(), RenderError> {
        let mut bytes = Vec::new();
        let mut encoder = png::Encoder::new(&mut bytes, self.width, self.height);
        encoder.set_color(png::ColorType::Rgb);
        encoder.set_depth(png::BitDepth::Eight);
        encoder.set_compression(compression);
        encoder.set_adaptive_filter(png::AdaptiveFilterType::Adaptive);
        let png_error = |e: png::EncodingError| RenderError::Png { path: path.to_path_buf(), message: e.to_string() };
        let mut writer = encoder.write_header().map_err(png_error)?;
        writer.write_image_data(&self.rgb).map_err(png_error)?;
        writer.finish().map_err(png_error)?;
        atomic::write(path, bytes).map_err(|source| RenderError::Io { path: path.to_path_buf(), source })
    }

    /// Reads an 8-bit RGB PNG file.
    pub fn read_png(path: &Path) -> Result<Image, RenderError> {
        let file = std::fs::File::open(path).map_err(|source| RenderError::Io { path: path.to_path_buf(), source })?;
        let png_error = |message: String| RenderError::Png { path: path.to_path_buf(), message };
        let mut reader =
            png::Decoder::new(std::io::BufReader::new(file)).read_info().map_err(|e| png_error(e.to_string()))?;
        let mut rgb = vec![0; reader.output_buffer_size()];
        let info = reader.next_frame(&mut rgb).map_err(|e| png_error(e.to_string()))?;
        if info.color_type != png::ColorType::Rgb || info.bit_depth != png::BitDepth::Eight {
            return Err(png_error(format!("{:?} {:?}, not 8-bit RGB", info.color_type, info.bit_depth)));
        }
        rgb.truncate(info.buffer_size());
        Ok(Image { width: info.width, height: info.height, rgb })
    }
}

/// Peak signal-to-noise ratio of `b` against `a` \[dB\] (8 bits: 10 log10(255^2 / MSE)); infinite
/// for equal images. Panics on images of different sizes.
pub fn psnr(a: &Image, b: &Image) -> f64 {
    assert_eq!((a.width, a.height), (b.width, b.height), "images of different sizes");
    let mse = a.rgb.iter().zip(&b.rgb).map(|(&x, &y)| (x as f64 - y as f64).powi(2)).sum::<f64>() / a.rgb.len() as f64;
    10.0 * (255.0f64 * 255.0 / mse).log10()
}

/// An animated PNG (APNG) written frame by frame, under its name only once finished
/// (`io::atomic::Pending`).
pub struct Animation {
    path: PathBuf,
    writer: png::Writer<BufWriter<std::fs::File>>,
    pending: atomic::Pending,
}

impl Animation {
    /// Starts `path` for `frames` frames of `width` x `height`, shown `1 / fps` s each, looping.
    pub fn create(path: &Path, width: u32, height: u32, frames: u32, fps: f64) -> Result<Animation, RenderError> {
        let (file, pending) =
            atomic::begin(path).map_err(|source| RenderError::Io { path: path.to_path_buf(), source })?;
        let png_error = |e: png::EncodingError| RenderError::Png { path: path.to_path_buf(), message: e.to_string() };
        let mut encoder = png::Encoder::new(BufWriter::new(file), width, height);
        encoder.set_color(png::ColorType::Rgb);
        encoder.set_depth(png::BitDepth::Eight);
        encoder.set_animated(frames.max(1), 0).map_err(png_error)?;
        let delay = (1000.0 / fps).round().clamp(1.0, u16::MAX as f64) as u16;
        encoder.set_frame_delay(delay, 1000).map_err(png_error)?;
        let writer = encoder.write_header().map_err(png_error)?;
        Ok(Animation { path: path.to_path_buf(), writer, pending })
    }

    pub fn push(&mut self, image: &Image) -> Result<(), RenderError> {
        self.writer
            .write_image_data(&image.rgb)
            .map_err(|e| RenderError::Png { path: self.path.clone(), message: e.to_string() })
    }

    /// Ends the animation (its writer flushes every byte into the file) and puts it in place.
    pub fn finish(self) -> Result<(), RenderError> {
        let path = self.path;
        self.writer.finish().map_err(|e| RenderError::Png { path: path.clone(), message: e.to_string() })?;
        self.pending.commit().map_err(|source| RenderError::Io { path, source })
    }
}
