//! Image output: tone mapping to 8-bit sRGB, PNG and EXR encoding, and EXR
//! reading (for references).

use crate::render::Image;
use rayon::prelude::*;
use std::io::Cursor;
use std::path::Path;
use std::sync::OnceLock;

#[derive(Debug, thiserror::Error)]
pub enum ImageError {
    #[error("cannot encode PNG: {0}")]
    Png(String),
    #[error("cannot encode or decode EXR: {0}")]
    Exr(String),
    #[error("{path}: {message}")]
    File { path: String, message: String },
    #[error("unknown image format for {0:?}: use .png or .exr")]
    UnknownFormat(String),
}

/// The sRGB transfer curve of a linear value in [0, 1].
fn srgb_encode(x: f32) -> f32 {
    if x <= 0.003_130_8 {
        12.92 * x
    } else {
        1.055 * x.powf(1.0 / 2.4) - 0.055
    }
}

/// 16 bits of linear input to 8-bit sRGB; 64 KiB, shared.
const LUT_BITS: u32 = 16;
fn lut() -> &'static [u8] {
    static LUT: OnceLock<Vec<u8>> = OnceLock::new();
    LUT.get_or_init(|| {
        let n = 1usize << LUT_BITS;
        (0..n)
            .map(|i| {
                let x = (i as f32 + 0.5) / n as f32;
                (srgb_encode(x) * 255.0 + 0.5).clamp(0.0, 255.0) as u8
            })
            .collect()
    })
}

/// Linear RGB to 8-bit sRGB, multiplied by 2^exposure and clamped.
pub fn to_srgb8(img: &Image, exposure: f32) -> Vec<u8> {
    let lut = lut();
    let scale = 2f32.powf(exposure) * (1u32 << LUT_BITS) as f32;
    let max = (1usize << LUT_BITS) - 1;
    let mut out = vec![0u8; img.data.len() * 3];
    out.par_chunks_mut(3 * 1024)
        .zip(img.data.par_chunks(1024))
        .for_each(|(o, px)| {
            for (o, p) in o.chunks_exact_mut(3).zip(px) {
                for k in 0..3 {
                    let v = p[k] * scale;
                    // NaN and negatives map to 0, large values to white.
                    let i = if v > 0.0 { (v as usize).min(max) } else { 0 };
                    o[k] = lut[i];
                }
            }
        });
    out
}

/// A PNG (8-bit sRGB, fast compression: this is for live frames too).
pub fn encode_png(img: &Image, exposure: f32) -> Result<Vec<u8>, ImageError> {
    use image::codecs::png::{CompressionType, FilterType, PngEncoder};
    use image::ImageEncoder;
    let rgb = to_srgb8(img, exposure);
    let mut buf = Vec::with_capacity(rgb.len() / 2);
    PngEncoder::new_with_quality(&mut buf, CompressionType::Fast, FilterType::Sub)
        .write_image(&rgb, img.width, img.height, image::ExtendedColorType::Rgb8)
        .map_err(|e| ImageError::Png(e.to_string()))?;
    Ok(buf)
}

/// An OpenEXR file of linear float32 RGB (RLE compression).
pub fn encode_exr(img: &Image) -> Result<Vec<u8>, ImageError> {
    use exr::prelude::*;
    let (w, h) = (img.width as usize, img.height as usize);
    let channels = SpecificChannels::rgb(|Vec2(x, y): Vec2<usize>| {
        let p = img.data[y * w + x];
        (p[0], p[1], p[2])
    });
    let layer = Layer::new(
        (w, h),
        LayerAttributes::default(),
        Encoding::FAST_LOSSLESS,
        channels,
    );
    let mut buf = Cursor::new(Vec::new());
    exr::prelude::Image::from_layer(layer)
        .write()
        .to_buffered(&mut buf)
        .map_err(|e| ImageError::Exr(e.to_string()))?;
    Ok(buf.into_inner())
}

/// Reads the RGB channels of the first layer of an EXR file in memory.
pub fn decode_exr(bytes: &[u8]) -> Result<Image, ImageError> {
    use exr::prelude::*;
    let img = read()
        .no_deep_data()
        .largest_resolution_level()
        .rgba_channels(
            |size: Vec2<usize>, _: &RgbaChannels| {
                crate::render::Image::new(size.width() as u32, size.height() as u32)
            },
            |img: &mut crate::render::Image,
             pos: Vec2<usize>,
             (r, g, b, _a): (f32, f32, f32, f32)| {
                let w = img.width as usize;
                img.data[pos.y() * w + pos.x()] = [r, g, b];
            },
        )
        .first_valid_layer()
        .all_attributes()
        .from_buffered(Cursor::new(bytes))
        .map_err(|e| ImageError::Exr(e.to_string()))?;
    Ok(img.layer_data.channel_data.pixels)
}

pub fn read_exr(path: &Path) -> Result<Image, ImageError> {
    let bytes = std::fs::read(path).map_err(|e| ImageError::File {
        path: path.display().to_string(),
        message: e.to_string(),
    })?;
    decode_exr(&bytes).map_err(|e| ImageError::File {
        path: path.display().to_string(),
        message: e.to_string(),
    })
}

/// Writes `img` to `path`, as PNG or EXR by its extension.
pub fn write(img: &Image, path: &Path, exposure: f32) -> Result<(), ImageError> {
    let ext = path
        .extension()
        .and_then(|e| e.to_str())
        .map(|e| e.to_ascii_lowercase());
    let bytes = match ext.as_deref() {
        Some("png") => encode_png(img, exposure)?,
        Some("exr") => encode_exr(img)?,
        _ => return Err(ImageError::UnknownFormat(path.display().to_string())),
    };
    std::fs::write(path, bytes).map_err(|e| ImageError::File {
        path: path.display().to_string(),
        message: e.to_string(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exr_round_trips() {
        let mut img = Image::new(7, 5);
        for (i, p) in img.data.iter_mut().enumerate() {
            *p = [i as f32 * 0.25, 1e-6 * i as f32, 1e4];
        }
        let back = decode_exr(&encode_exr(&img).unwrap()).unwrap();
        assert_eq!((back.width, back.height), (7, 5));
        assert_eq!(back.data, img.data);
    }

    #[test]
    fn srgb_curve() {
        let mut img = Image::new(4, 1);
        img.data = vec![[0.0; 3], [1.0; 3], [0.5; 3], [f32::NAN, -1.0, 100.0]];
        let px = to_srgb8(&img, 0.0);
        assert_eq!(&px[0..3], &[0, 0, 0]);
        assert_eq!(&px[3..6], &[255, 255, 255]);
        assert_eq!(px[6], 188); // sRGB(0.5) = 0.7354
        assert_eq!(&px[9..12], &[0, 0, 255]);
        let png = encode_png(&img, 0.0).unwrap();
        assert_eq!(&png[1..4], b"PNG");
    }
}
