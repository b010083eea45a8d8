//! ROS `map_server` occupancy maps: a YAML file naming a PNG or PGM image.
//!
//! The YAML (parsed with yaml-rust2) keys read are `image` (relative to the YAML's folder),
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
//!
//! # Limits on input
//! Only regular files are read (a FIFO would block forever). The YAML may
//! hold at most [`MAX_YAML_BYTES`], the image file [`MAX_IMAGE_FILE_BYTES`];
//! an image may declare at most [`MAX_MAP_PIXELS`] pixels, checked against
//! its header (and, for PGM, against the bytes present) before any pixel
//! buffer is allocated; PNGs are decoded under the decoder's own memory
//! limit. The image path is resolved relative to the YAML's folder and must
//! stay inside it (after following symlinks) unless the caller opts in with
//! [`ImagePaths::Anywhere`].

use super::track::Track;
use crate::error::{Error, Result};
use crate::geometry::Pose;
use crate::persist::read_regular_file;
use std::path::Path;

/// Most pixels a map image may declare (2^26, e.g. 8192 x 8192; a 100 m
/// track at 5 cm per pixel has 2000 x 2000).
pub const MAX_MAP_PIXELS: usize = 1 << 26;
/// Largest map YAML read (1 MiB).
pub const MAX_YAML_BYTES: u64 = 1 << 20;
/// Largest image file read (256 MiB: an uncompressed 16-bit PGM of
/// [`MAX_MAP_PIXELS`] is 128 MiB).
pub const MAX_IMAGE_FILE_BYTES: u64 = 1 << 28;

/// Where a map YAML's `image` may point.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum ImagePaths {
    /// Only inside the YAML file's folder (or below it).
    #[default]
    InsideMapFolder,
    /// Anywhere the process can read (an explicit opt-in for trusted maps).
    Anywhere,
}

/// Checks declared image dimensions against [`MAX_MAP_PIXELS`].
fn checked_pixels(width: usize, height: usize, format: &str) -> Result<usize> {
    match width.checked_mul(height) {
        Some(n) if n > 0 && n <= MAX_MAP_PIXELS => Ok(n),
        _ => Err(Error::param(
            "image",
            format!(
                "{format} declares {width} x {height} pixels; at most {MAX_MAP_PIXELS} \
                 (and at least 1) are accepted"
            ),
        )),
    }
}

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

/// A value of the map YAML's top-level mapping: a scalar, a sequence of
/// scalars, or something nested deeper (which no key read here takes).
#[derive(Debug, Clone, PartialEq)]
enum Value {
    Scalar(String),
    List(Vec<String>),
    Nested,
}

/// Reads the YAML's first document as a flat mapping, event by event with
/// yaml-rust2's parser (block or flow lists, quoting, comments, `---`), so
/// that no tree is built: nested values are skipped with a depth counter
/// (no recursion; the parser refuses deep nesting itself), and aliases (the
/// "billion laughs" expansion) are refused.
fn top_level_mapping(text: &str) -> Result<Vec<(String, Value)>> {
    use yaml_rust2::parser::{Event, Parser};

    let bad = |what: String| Error::param("map_yaml", what);
    let mut parser = Parser::new_from_str(text);
    let mut next = || -> Result<Event> {
        parser
            .next_token()
            .map(|(event, _)| event)
            .map_err(|e| bad(format!("not valid YAML: {e}")))
    };
    loop {
        match next()? {
            Event::StreamStart | Event::DocumentStart | Event::Nothing => continue,
            Event::MappingStart(..) => break,
            Event::StreamEnd => return Ok(Vec::new()),
            _ => return Err(bad("the map YAML must be a mapping of `key: value`".into())),
        }
    }
    let mut out = Vec::new();
    loop {
        let key = match next()? {
            Event::MappingEnd => return Ok(out),
            Event::Scalar(k, ..) => k,
            Event::Alias(_) => return Err(bad("YAML aliases are not supported".into())),
            _ => return Err(bad("map YAML keys must be plain scalars".into())),
        };
        let value = match next()? {
            Event::Scalar(v, ..) => Value::Scalar(v),
            Event::Alias(_) => return Err(bad("YAML aliases are not supported".into())),
            Event::SequenceStart(..) => {
                let (mut items, mut depth, mut nested) = (Vec::new(), 1usize, false);
                while depth > 0 {
                    match next()? {
                        Event::Scalar(v, ..) if depth == 1 => items.push(v),
                        Event::SequenceStart(..) | Event::MappingStart(..) => {
                            depth += 1;
                            nested = true;
                        }
                        Event::SequenceEnd | Event::MappingEnd => depth -= 1,
                        Event::Alias(_) => {
                            return Err(bad("YAML aliases are not supported".into()))
                        }
                        Event::StreamEnd => return Err(bad("unterminated list".into())),
                        _ => {}
                    }
                }
                if nested {
                    Value::Nested
                } else {
                    Value::List(items)
                }
            }
            Event::MappingStart(..) => {
                let mut depth = 1usize;
                while depth > 0 {
                    match next()? {
                        Event::SequenceStart(..) | Event::MappingStart(..) => depth += 1,
                        Event::SequenceEnd | Event::MappingEnd => depth -= 1,
                        Event::Alias(_) => {
                            return Err(bad("YAML aliases are not supported".into()))
                        }
                        Event::StreamEnd => return Err(bad("unterminated mapping".into())),
                        _ => {}
                    }
                }
                Value::Nested
            }
            _ => return Err(bad(format!("`{key}` has no value"))),
        };
        out.push((key, value));
    }
}

fn number(text: &str, key: &'static str) -> Result<f64> {
    text.trim()
        .parse::<f64>()
        .map_err(|_| Error::param(key, format!("`{}` is not a number", text.trim())))
}

fn scalar<'a>(value: &'a Value, key: &'static str) -> Result<&'a str> {
    match value {
        Value::Scalar(s) => Ok(s),
        _ => Err(Error::param(key, "expected a single value, got a list")),
    }
}

fn pose3(value: &Value, key: &'static str) -> Result<[f64; 3]> {
    match value {
        Value::List(items) if items.len() == 3 => Ok([
            number(&items[0], key)?,
            number(&items[1], key)?,
            number(&items[2], key)?,
        ]),
        Value::List(_) => Err(Error::param(key, "needs [x, y, yaw]")),
        _ => Err(Error::param(key, "expected a list [x, y, yaw]")),
    }
}

/// `negate` as map_server reads it: an integer (0 or not), or a YAML
/// boolean; anything else (`0.5`, `nan`) is refused, as map_server does.
fn flag(text: &str, key: &'static str) -> Result<bool> {
    match text.trim() {
        "true" | "True" | "TRUE" => Ok(true),
        "false" | "False" | "FALSE" => Ok(false),
        other => other.parse::<i64>().map(|n| n != 0).map_err(|_| {
            Error::param(
                key,
                format!("must be an integer (0 or 1) or true / false, got {other:?}"),
            )
        }),
    }
}

impl MapYaml {
    /// Parses a map_server YAML (any YAML spelling of its flat `key: value`
    /// mapping, e.g. `origin` as a flow `[x, y, yaw]` or a block list,
    /// `negate: 0` or `negate: false`). Unknown keys (such as `mode`) are
    /// ignored; a known key given twice is an error.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] for text that is not YAML, or naming the
    /// missing, repeated or malformed key.
    pub fn parse(text: &str) -> Result<MapYaml> {
        let (mut image, mut resolution, mut origin) = (None, None, None);
        let (mut negate, mut occ, mut free, mut start) = (false, 0.65, 0.196, None);
        let mut seen: Vec<&'static str> = Vec::new();
        for (key, value) in top_level_mapping(text)? {
            let key: &'static str = match key.as_str() {
                "image" => "image",
                "resolution" => "resolution",
                "origin" => "origin",
                "start_pose" => "start_pose",
                "negate" => "negate",
                "occupied_thresh" => "occupied_thresh",
                "free_thresh" => "free_thresh",
                _ => continue,
            };
            if seen.contains(&key) {
                return Err(Error::param(key, "is given twice in the map YAML"));
            }
            seen.push(key);
            match key {
                "image" => image = Some(scalar(&value, key)?.to_string()),
                "resolution" => resolution = Some(number(scalar(&value, key)?, key)?),
                "origin" => origin = Some(pose3(&value, key)?),
                "start_pose" => start = Some(pose3(&value, key)?),
                "negate" => negate = flag(scalar(&value, key)?, key)?,
                "occupied_thresh" => occ = number(scalar(&value, key)?, key)?,
                _ => free = number(scalar(&value, key)?, key)?,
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
        if start.is_some_and(|s: [f64; 3]| s.iter().any(|v| !v.is_finite())) {
            return Err(Error::param("start_pose", "must be finite"));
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
    // RGBA at 8 bits, the largest output of `normalize_to_color8`.
    let limits = png::Limits {
        bytes: MAX_MAP_PIXELS * 4,
    };
    let mut decoder = png::Decoder::new_with_limits(std::io::Cursor::new(bytes), limits);
    decoder.set_transformations(png::Transformations::normalize_to_color8());
    let bad = |e: png::DecodingError| Error::param("image", format!("PNG decoding failed: {e}"));
    let mut reader = decoder.read_info().map_err(bad)?;
    let (w, h) = (reader.info().width as usize, reader.info().height as usize);
    checked_pixels(w, h, "the PNG header")?;
    // Deflate expands at most 1032:1, so a short file cannot hold a large
    // image: refuse before allocating the output.
    let raw = reader.info().raw_bytes() as u64;
    let holds = 1032 * bytes.len() as u64 + 4096;
    if raw > holds {
        return Err(Error::param(
            "image",
            format!(
                "the PNG header declares {w} x {h} pixels ({raw} bytes), more than its {} \
                 bytes can hold",
                bytes.len()
            ),
        ));
    }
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
    if magic != "P5" && magic != "P2" {
        return Err(bad(&format!("unsupported magic `{magic}`")));
    }
    let w = num(&mut pos)?;
    let h = num(&mut pos)?;
    let maxval = num(&mut pos)?;
    if maxval == 0 || maxval > 65535 {
        return Err(bad("maxval must lie in [1, 65535]"));
    }
    let n = checked_pixels(w, h, "the PGM header")?;
    let bpp = if maxval > 255 { 2 } else { 1 };
    // The single whitespace after maxval, then the pixels: a binary PGM
    // holds `bpp` bytes per pixel, an ASCII one at least two (a digit and
    // a separator, the last one's optional).
    let available = bytes.len().saturating_sub(pos + 1);
    let needed = if magic == "P5" { n * bpp } else { 2 * n - 1 };
    if available < needed {
        return Err(bad(&format!(
            "{w} x {h} pixels need {needed} bytes, the file holds {available}"
        )));
    }
    // A pixel above maxval is a broken file, not a white pixel.
    let scale = |v: usize| {
        if v > maxval {
            return Err(bad(&format!("a pixel of {v} is above maxval {maxval}")));
        }
        Ok(((v * 255 + maxval / 2) / maxval) as u8)
    };
    let mut pixels = Vec::with_capacity(n);
    match magic.as_str() {
        "P5" => {
            pos += 1; // the single whitespace after maxval
            let data = bytes
                .get(pos..pos + n * bpp)
                .ok_or_else(|| bad("truncated pixel data"))?;
            for px in data.chunks_exact(bpp) {
                let v = if bpp == 2 {
                    ((px[0] as usize) << 8) | px[1] as usize
                } else {
                    px[0] as usize
                };
                pixels.push(scale(v)?);
            }
        }
        _ => {
            for _ in 0..n {
                pixels.push(scale(num(&mut pos)?)?);
            }
        }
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

/// Loads a track from a map_server YAML file and its image, which must lie
/// in the YAML's folder (see [`load_map_yaml_with`] to allow others).
///
/// The start pose is the YAML's `start_pose` if present, else `start`.
///
/// # Errors
/// [`Error::Io`] if a file cannot be read; [`Error::InvalidParameter`] for a
/// malformed YAML or image, a file that is not regular or is over the limits
/// in the module docs, an image outside the YAML's folder, or a map whose
/// free area around the start is not a closed loop.
pub fn load_map_yaml(path: &Path, start: Pose) -> Result<Track> {
    load_map_yaml_with(path, start, ImagePaths::InsideMapFolder)
}

/// [`load_map_yaml`] with a choice of where the image may lie.
///
/// # Errors
/// As [`load_map_yaml`].
pub fn load_map_yaml_with(path: &Path, start: Pose, images: ImagePaths) -> Result<Track> {
    let raw = read_regular_file(path, MAX_YAML_BYTES, "map_yaml")?;
    let text = String::from_utf8(raw)
        .map_err(|_| Error::param("map_yaml", format!("{} is not UTF-8", path.display())))?;
    let yaml = MapYaml::parse(&text)?;
    let folder = match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p,
        _ => Path::new("."),
    };
    let image_path = folder.join(&yaml.image);
    if images == ImagePaths::InsideMapFolder {
        let outside = || {
            Error::param(
                "image",
                format!(
                    "`{}` lies outside the map's folder {}; pass the opt-in to load \
                     images from elsewhere",
                    yaml.image,
                    folder.display()
                ),
            )
        };
        let dir = folder.canonicalize()?;
        let img = image_path.canonicalize()?;
        if !img.starts_with(&dir) {
            return Err(outside());
        }
    }
    let bytes = read_regular_file(&image_path, MAX_IMAGE_FILE_BYTES, "image")?;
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
        assert!(MapYaml::parse("image: x.png\nresolution: [0.1]\norigin: [0, 0, 0]\n").is_err());
        assert!(
            MapYaml::parse("image: x.png\nimage: y.png\nresolution: 0.1\norigin: [0, 0, 0]\n")
                .is_err()
        );
        assert!(MapYaml::parse("image: x.png\nresolution: 0.1\norigin: [0, 0, 0.5]\n").is_err());
    }

    #[test]
    fn bad_resolution_origin_and_thresholds_name_their_key() {
        let yaml = |line: &str| {
            let base = "image: x.png\nresolution: 0.1\norigin: [0, 0, 0]\n";
            MapYaml::parse(&format!("{base}{line}\n"))
        };
        let cases = [
            ("resolution: 0", "resolution"),
            ("resolution: -0.05", "resolution"),
            ("origin: [1e999, 0, 0]", "origin"),
            ("origin: [0, -1e999, 0]", "origin"),
            ("occupied_thresh: 1.5", "free_thresh"),
            ("free_thresh: -0.1", "free_thresh"),
            ("occupied_thresh: 0.3\nfree_thresh: 0.6", "free_thresh"),
        ];
        for (line, key) in cases {
            // The later line of a repeated key is refused as a duplicate,
            // so each case replaces the base line instead.
            let key_of_line = line.split(':').next().unwrap();
            let text = format!(
                "image: x.png\n{}{}{line}\n",
                if key_of_line == "resolution" {
                    ""
                } else {
                    "resolution: 0.1\n"
                },
                if key_of_line == "origin" {
                    ""
                } else {
                    "origin: [0, 0, 0]\n"
                },
            );
            match MapYaml::parse(&text) {
                Err(Error::InvalidParameter { name, .. }) => assert_eq!(name, key, "{line}"),
                other => panic!("{line}: {other:?}"),
            }
        }
        assert!(yaml("occupied_thresh: 0.6\nfree_thresh: 0.6").is_ok());
    }

    #[test]
    fn block_lists_booleans_and_unknown_keys_parse() {
        let y = MapYaml::parse(
            "image: track.png\nresolution: 0.05\norigin:\n  - -50.0\n  - -50.3\n  - 0.0\n\
             negate: false\nmode: trinary\nextra: {a: [1, [2]]}\nfree_thresh: 0.35\n",
        )
        .unwrap();
        assert_eq!(y.origin, [-50.0, -50.3, 0.0]);
        assert!(!y.negate);
        assert_eq!(y.free_thresh, 0.35);
        let y =
            MapYaml::parse("---\nimage: 'm.pgm'\nresolution: 1\norigin: [1, 2, 0]\nnegate: 1\n")
                .unwrap();
        assert_eq!(
            (y.image.as_str(), y.resolution_m, y.negate),
            ("m.pgm", 1.0, true)
        );
    }

    #[test]
    fn aliases_and_non_mappings_are_refused() {
        let bomb =
            "a: &a [x, x, x]\nb: &b [*a, *a, *a]\nimage: m.png\nresolution: 1\norigin: [0, 0, 0]\n";
        assert!(MapYaml::parse(bomb).is_err());
        assert!(MapYaml::parse("- image\n- m.png\n").is_err());
        assert!(MapYaml::parse("image: [unclosed\n").is_err());
        // Deep nesting: the parser's own recursion limit refuses it (an
        // error, never a stack overflow); shallow nesting is skipped.
        let deep = format!(
            "x: {}{}\nimage: m.png\nresolution: 1\norigin: [0, 0, 0]\n",
            "[".repeat(100_000),
            "]".repeat(100_000)
        );
        assert!(MapYaml::parse(&deep).is_err());
        let y = MapYaml::parse("x: [[[1]]]\nimage: m.png\nresolution: 1\norigin: [0, 0, 0]\n");
        assert_eq!(y.unwrap().image, "m.png");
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
        // A pixel above maxval is refused, not clamped to white.
        let e = decode_pgm(b"P2\n3 1\n100\n0 50 101\n").unwrap_err();
        assert!(e.to_string().contains("above maxval"), "{e}");
        let e = decode_pgm(b"P5 2 1 100\n\x00\xc8").unwrap_err();
        assert!(e.to_string().contains("above maxval"), "{e}");
        assert!(decode_pgm(b"P2\n3 1\n100\n0 50 100\n").is_ok());
    }

    #[test]
    fn negate_is_an_integer_or_a_boolean() {
        let with = |v: &str| {
            MapYaml::parse(&format!(
                "image: m.png\nresolution: 1\norigin: [0, 0, 0]\nnegate: {v}\n"
            ))
        };
        for (v, negate) in [
            ("0", false),
            ("1", true),
            ("true", true),
            ("false", false),
            ("2", true),
        ] {
            assert_eq!(with(v).unwrap().negate, negate, "{v}");
        }
        for v in ["0.5", "nan", "1e-300", "yes please"] {
            match with(v) {
                Err(Error::InvalidParameter { name: "negate", .. }) => {}
                other => panic!("negate: {v} gave {other:?}"),
            }
        }
    }

    #[test]
    fn image_headers_are_checked_before_allocation() {
        // w x h wraps to 0 in 64 bits.
        let e = decode_pgm(b"P5 4294967296 4294967296 255\n").unwrap_err();
        assert!(e.to_string().contains("declares"), "{e}");
        // Within the pixel cap but far more than the file holds.
        let e = decode_pgm(b"P5 8000 8000 255\n\x00\x00").unwrap_err();
        assert!(e.to_string().contains("the file holds"), "{e}");
        let e = decode_pgm(b"P2 8000 8000 255\n0 0").unwrap_err();
        assert!(e.to_string().contains("the file holds"), "{e}");
        assert!(decode_pgm(b"P2 2 1 255\n0 7").is_ok());
        assert!(decode_pgm(b"P6 2 1 255\n000000").is_err());
    }

    #[test]
    fn a_pgm_size_that_wraps_to_a_few_pixels_is_refused() {
        // (2^63 + 1) x 2 wraps to 2 in 64 bits, so the two pixel bytes
        // present would pass for the whole image.
        let e = decode_pgm(b"P5 9223372036854775809 2 255\n\x00\x00").unwrap_err();
        assert!(e.to_string().contains("declares"), "{e}");
    }

    /// A PNG of `w x h` grey pixels whose IDAT is empty: a header only.
    fn png_header_only(w: u32, h: u32) -> Vec<u8> {
        fn chunk(out: &mut Vec<u8>, kind: &[u8; 4], data: &[u8]) {
            out.extend_from_slice(&(data.len() as u32).to_be_bytes());
            let start = out.len();
            out.extend_from_slice(kind);
            out.extend_from_slice(data);
            let crc = crc32(&out[start..]);
            out.extend_from_slice(&crc.to_be_bytes());
        }
        fn crc32(bytes: &[u8]) -> u32 {
            let mut c = 0xFFFF_FFFFu32;
            for &b in bytes {
                c ^= b as u32;
                for _ in 0..8 {
                    c = if c & 1 == 1 {
                        0xEDB8_8320 ^ (c >> 1)
                    } else {
                        c >> 1
                    };
                }
            }
            !c
        }
        let mut out = b"\x89PNG\r\n\x1a\n".to_vec();
        let mut ihdr = Vec::new();
        ihdr.extend_from_slice(&w.to_be_bytes());
        ihdr.extend_from_slice(&h.to_be_bytes());
        ihdr.extend_from_slice(&[8, 0, 0, 0, 0]);
        chunk(&mut out, b"IHDR", &ihdr);
        chunk(&mut out, b"IDAT", &[]);
        chunk(&mut out, b"IEND", &[]);
        out
    }

    #[test]
    fn a_png_declaring_huge_dimensions_is_refused_before_decoding() {
        let png = png_header_only(200_000, 200_000);
        assert!(png.len() < 100);
        let e = decode_png(&png).unwrap_err();
        assert!(e.to_string().contains("declares"), "{e}");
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

    mod properties {
        use super::*;
        use proptest::prelude::*;

        fn dimension() -> impl Strategy<Value = u64> {
            prop_oneof![0u64..64, 0u64..100_000, Just(1u64 << 32), any::<u64>()]
        }

        proptest! {
            #![proptest_config(ProptestConfig::with_cases(2048))]

            /// Any PGM header over any tail decodes to exactly `w * h`
            /// pixels or is refused; it never panics or over-allocates.
            #[test]
            fn pgm_headers(
                ascii in any::<bool>(), w in dimension(), h in dimension(),
                maxval in prop_oneof![0u64..70_000, any::<u64>()],
                tail in proptest::collection::vec(any::<u8>(), 0..256),
            ) {
                let mut bytes = format!("{} {w} {h} {maxval}\n", if ascii { "P2" } else { "P5" })
                    .into_bytes();
                bytes.extend_from_slice(&tail);
                if let Ok(img) = decode_pgm(&bytes) {
                    prop_assert_eq!((img.width as u64, img.height as u64), (w, h));
                    prop_assert_eq!(img.pixels.len() as u64, w * h);
                }
            }

            /// A PNG header declaring any size is decoded or refused, never
            /// allocated beyond the pixel cap.
            #[test]
            fn png_headers(w in 0u32..=u32::MAX, h in 0u32..=u32::MAX) {
                let png = png_header_only(w, h);
                if let Ok(img) = decode_png(&png) {
                    prop_assert!(img.width * img.height <= MAX_MAP_PIXELS);
                }
            }

            /// Arbitrary text never panics the YAML parser, and what it
            /// accepts is valid.
            #[test]
            fn yaml_text(text in "(image|resolution|origin|negate|start_pose|free_thresh|occupied_thresh|[a-z#]{0,4})(: ?)([-0-9.e\\[\\], ]{0,24}|[a-z./]{0,10})(\n(image: m.png|resolution: [-0-9.e]{1,6}|origin: \\[[-0-9., ]{0,16}\\]|[^\n]{0,20}))*") {
                if let Ok(y) = MapYaml::parse(&text) {
                    prop_assert!(y.resolution_m.is_finite() && y.resolution_m > 0.0);
                    prop_assert!(y.origin.iter().all(|v| v.is_finite()));
                    prop_assert!(y.free_thresh <= y.occupied_thresh);
                }
            }
        }
    }
}
