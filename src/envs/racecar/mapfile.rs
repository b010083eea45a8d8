//! ROS `map_server` occupancy maps: a YAML file naming a PNG or PGM image.
//!
//! The YAML keys read are `image` (relative to the YAML's folder),
//! `resolution` (m/pixel), `origin: [x, y, yaw]` (world pose of the image's
//! lower-left corner; a non-zero yaw is rejected), `negate`,
//! `occupied_thresh` and `free_thresh`. Optionally `start_pose: [x, y, yaw]`
//! (a spikemap extension that map_server ignores) sets the start; otherwise
//! the caller's start is used (racecar_gym starts every track at world
//! (0, 0), facing +x).
//!
//! Pixel classes follow map_server's trinary mode: with grey value `v` in
//! 0..=255, `occ = (255 - v) / 255` (`v / 255` when `negate`); a pixel is free
//! when `occ < free_thresh`, occupied when `occ > occupied_thresh`, unknown
//! otherwise. Unknown pixels are not drivable. Colour images are averaged
//! to grey; 16-bit images are reduced to 8 bits.

use super::track::Track;
use crate::error::{Error, Result};
use crate::geometry::Pose;
use std::path::Path;

/// The parsed `map_server` YAML header.
#[derive(Debug, Clone, PartialEq)]
pub struct MapYaml {
    /// Image path as written in the YAML.
    pub image: String,
    /// Metres per pixel.
    pub resolution_m: f64,
    /// World pose of the lower-left pixel corner `[x, y, yaw]`.
    pub origin: [f64; 3],
    /// Whether black means free.
    pub negate: bool,
    /// Occupancy above which a pixel is a wall.
    pub occupied_thresh: f64,
    /// Occupancy below which a pixel is free.
    pub free_thresh: f64,
    /// Optional start pose `[x, y, yaw]` (spikemap extension).
    pub start_pose: Option<[f64; 3]>,
}

fn parse_list(value: &str, key: &'static str) -> Result<Vec<f64>> {
    let inner = value
        .trim()
        .strip_prefix('[')
        .and_then(|v| v.strip_suffix(']'))
        .ok_or_else(|| Error::param(key, format!("expected a list [a, b, c], got `{value}`")))?;
    inner
        .split(',')
        .map(|s| {
            s.trim()
                .parse::<f64>()
                .map_err(|_| Error::param(key, format!("`{}` is not a number", s.trim())))
        })
        .collect()
}

fn parse_number(value: &str, key: &'static str) -> Result<f64> {
    value
        .trim()
        .parse::<f64>()
        .map_err(|_| Error::param(key, format!("`{}` is not a number", value.trim())))
}

impl MapYaml {
    /// Parses the flat `key: value` YAML that map_server writes.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] naming the missing or malformed key.
    pub fn parse(text: &str) -> Result<MapYaml> {
        let (mut image, mut resolution, mut origin) = (None, None, None);
        let (mut negate, mut occ, mut free, mut start) = (false, 0.65, 0.196, None);
        for raw in text.lines() {
            let line = match raw.find('#') {
                Some(i) => &raw[..i],
                None => raw,
            };
            let Some((key, value)) = line.split_once(':') else {
                continue;
            };
            let value = value.trim();
            match key.trim() {
                "image" => image = Some(value.trim_matches(|c| c == '"' || c == '\'').to_string()),
                "resolution" => resolution = Some(parse_number(value, "resolution")?),
                "origin" => {
                    let v = parse_list(value, "origin")?;
                    if v.len() != 3 {
                        return Err(Error::param("origin", "needs [x, y, yaw]"));
                    }
                    origin = Some([v[0], v[1], v[2]]);
                }
                "start_pose" => {
                    let v = parse_list(value, "start_pose")?;
                    if v.len() != 3 {
                        return Err(Error::param("start_pose", "needs [x, y, yaw]"));
                    }
                    start = Some([v[0], v[1], v[2]]);
                }
                "negate" => negate = parse_number(value, "negate")? != 0.0,
                "occupied_thresh" => occ = parse_number(value, "occupied_thresh")?,
                "free_thresh" => free = parse_number(value, "free_thresh")?,
                _ => {}
            }
        }
        let image = image.ok_or_else(|| Error::param("image", "missing from the map YAML"))?;
        let resolution_m =
            resolution.ok_or_else(|| Error::param("resolution", "missing from the map YAML"))?;
        crate::error::require_positive("resolution", resolution_m)?;
        let origin = origin.ok_or_else(|| Error::param("origin", "missing from the map YAML"))?;
        if origin.iter().any(|v| !v.is_finite()) {
            return Err(Error::param("origin", "must be finite"));
        }
        if origin[2] != 0.0 {
            return Err(Error::param(
                "origin",
                "a rotated map (origin yaw != 0) is not supported",
            ));
        }
        if !(0.0..=1.0).contains(&free) || !(0.0..=1.0).contains(&occ) || free > occ {
            return Err(Error::param(
                "free_thresh",
                format!("need 0 <= free_thresh ({free}) <= occupied_thresh ({occ}) <= 1"),
            ));
        }
        Ok(MapYaml {
            image,
            resolution_m,
            origin,
            negate,
            occupied_thresh: occ,
            free_thresh: free,
            start_pose: start,
        })
    }
}

/// An 8-bit grey image, row 0 at the top.
#[derive(Debug, Clone)]
pub struct GreyImage {
    /// Pixels per row.
    pub width: usize,
    /// Rows.
    pub height: usize,
    /// `height * width` grey values, row-major from the top row.
    pub pixels: Vec<u8>,
}

/// Decodes a PNG (any colour type / bit depth) to 8-bit grey.
///
/// # Errors
/// [`Error::InvalidParameter`] for a corrupt image.
pub fn decode_png(bytes: &[u8]) -> Result<GreyImage> {
    let mut decoder = png::Decoder::new(std::io::Cursor::new(bytes));
    decoder.set_transformations(png::Transformations::normalize_to_color8());
    let bad = |e: png::DecodingError| Error::param("image", format!("PNG decoding failed: {e}"));
    let mut reader = decoder.read_info().map_err(bad)?;
    let mut buf = vec![0u8; reader.output_buffer_size()];
    let info = reader.next_frame(&mut buf).map_err(bad)?;
    let (w, h) = (info.width as usize, info.height as usize);
    let channels = info.color_type.samples();
    let data = &buf[..info.buffer_size()];
    let mut pixels = Vec::with_capacity(w * h);
    for row in data.chunks_exact(info.line_size) {
        for px in row[..w * channels].chunks_exact(channels) {
            let grey = match channels {
                1 | 2 => px[0] as u32,
                _ => (px[0] as u32 + px[1] as u32 + px[2] as u32) / 3,
            };
            pixels.push(grey as u8);
        }
    }
    Ok(GreyImage {
        width: w,
        height: h,
        pixels,
    })
}

/// Decodes a binary (P5) or ASCII (P2) PGM to 8-bit grey.
///
/// # Errors
/// [`Error::InvalidParameter`] for a malformed file.
pub fn decode_pgm(bytes: &[u8]) -> Result<GreyImage> {
    let bad = |why: &str| Error::param("image", format!("PGM decoding failed: {why}"));
    let mut pos = 0usize;
    // Header tokens, skipping whitespace and comments.
    let token = |pos: &mut usize| -> Option<String> {
        loop {
            while *pos < bytes.len() && bytes[*pos].is_ascii_whitespace() {
                *pos += 1;
            }
            if *pos < bytes.len() && bytes[*pos] == b'#' {
                while *pos < bytes.len() && bytes[*pos] != b'\n' {
                    *pos += 1;
                }
                continue;
            }
            break;
        }
        let start = *pos;
        while *pos < bytes.len() && !bytes[*pos].is_ascii_whitespace() {
            *pos += 1;
        }
        (start < *pos).then(|| String::from_utf8_lossy(&bytes[start..*pos]).into_owned())
    };
    let magic = token(&mut pos).ok_or_else(|| bad("empty file"))?;
    let num = |pos: &mut usize| -> Result<usize> {
        token(pos)
            .and_then(|t| t.parse::<usize>().ok())
            .ok_or_else(|| bad("bad header number"))
    };
    let w = num(&mut pos)?;
    let h = num(&mut pos)?;
    let maxval = num(&mut pos)?;
    if w == 0 || h == 0 || maxval == 0 || maxval > 65535 {
        return Err(bad("bad size or maxval"));
    }
    let scale = |v: usize| ((v.min(maxval) * 255 + maxval / 2) / maxval) as u8;
    let mut pixels = Vec::with_capacity(w * h);
    match magic.as_str() {
        "P5" => {
            pos += 1; // the single whitespace after maxval
            let bpp = if maxval > 255 { 2 } else { 1 };
            let data = bytes
                .get(pos..pos + w * h * bpp)
                .ok_or_else(|| bad("truncated pixel data"))?;
            for px in data.chunks_exact(bpp) {
                let v = if bpp == 2 {
                    ((px[0] as usize) << 8) | px[1] as usize
                } else {
                    px[0] as usize
                };
                pixels.push(scale(v));
            }
        }
        "P2" => {
            for _ in 0..w * h {
                pixels.push(scale(num(&mut pos)?));
            }
        }
        other => return Err(bad(&format!("unsupported magic `{other}`"))),
    }
    Ok(GreyImage {
        width: w,
        height: h,
        pixels,
    })
}

/// Free mask (`iy` growing with y, i.e. image rows flipped) under the YAML's
/// thresholds.
pub fn free_mask(image: &GreyImage, yaml: &MapYaml) -> Vec<bool> {
    let (w, h) = (image.width, image.height);
    let mut mask = vec![false; w * h];
    for row in 0..h {
        let iy = h - 1 - row;
        for col in 0..w {
            let v = image.pixels[row * w + col] as f64 / 255.0;
            let occ = if yaml.negate { v } else { 1.0 - v };
            mask[iy * w + col] = occ < yaml.free_thresh;
        }
    }
    mask
}

/// Loads a track from a map_server YAML file and its image.
///
/// The start pose is the YAML's `start_pose` if present, else `start`.
///
/// # Errors
/// [`Error::Io`] if a file cannot be read; [`Error::InvalidParameter`] for a
/// malformed YAML or image, or a map whose free area around the start is not
/// a closed loop.
pub fn load_map_yaml(path: &Path, start: Pose) -> Result<Track> {
    let text = std::fs::read_to_string(path)?;
    let yaml = MapYaml::parse(&text)?;
    let image_path = path
        .parent()
        .unwrap_or_else(|| Path::new("."))
        .join(&yaml.image);
    let bytes = std::fs::read(&image_path)?;
    let image = if bytes.starts_with(b"\x89PNG") {
        decode_png(&bytes)?
    } else if bytes.starts_with(b"P5") || bytes.starts_with(b"P2") {
        decode_pgm(&bytes)?
    } else {
        return Err(Error::param(
            "image",
            format!("{} is neither PNG nor PGM", image_path.display()),
        ));
    };
    let mask = free_mask(&image, &yaml);
    let start = yaml
        .start_pose
        .map(|s| Pose::new(s[0], s[1], s[2]))
        .unwrap_or(start);
    let name = path
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    Track::from_mask(
        &name,
        &mask,
        image.width,
        image.height,
        yaml.resolution_m,
        [yaml.origin[0], yaml.origin[1]],
        start,
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_map_server_yaml() {
        let y = MapYaml::parse(
            "# comment\nimage: \"a b.png\"\nresolution: 0.05\norigin: [-50.0, -50.3, 0.0]\n\
             negate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.35 # trailing\n",
        )
        .unwrap();
        assert_eq!(y.image, "a b.png");
        assert_eq!(y.origin, [-50.0, -50.3, 0.0]);
        assert_eq!((y.occupied_thresh, y.free_thresh), (0.65, 0.35));
        assert!(MapYaml::parse("image: x.png\norigin: [0, 0, 0]\n").is_err());
        assert!(MapYaml::parse("image: x.png\nresolution: 0.1\norigin: [0, 0, 0.5]\n").is_err());
    }

    #[test]
    fn pgm_binary_and_ascii_agree() {
        let ascii = b"P2\n# c\n3 2\n255\n0 128 255\n10 20 30\n";
        let mut bin = b"P5 3 2 255\n".to_vec();
        bin.extend_from_slice(&[0, 128, 255, 10, 20, 30]);
        let a = decode_pgm(ascii).unwrap();
        let b = decode_pgm(&bin).unwrap();
        assert_eq!(a.pixels, vec![0, 128, 255, 10, 20, 30]);
        assert_eq!(a.pixels, b.pixels);
        assert!(decode_pgm(b"P5 3 2 255\n\x00").is_err());
    }

    #[test]
    fn thresholds_and_row_flip() {
        let img = GreyImage {
            width: 2,
            height: 2,
            // top row: free, occupied; bottom row: unknown, free
            pixels: vec![255, 0, 128, 200],
        };
        let yaml = MapYaml::parse(
            "image: x\nresolution: 1\norigin: [0,0,0]\noccupied_thresh: 0.65\nfree_thresh: 0.35\n",
        )
        .unwrap();
        let m = free_mask(&img, &yaml);
        // iy = 0 is the bottom row.
        assert_eq!(m, vec![false, true, true, false]);
    }
}
