//! ROS map_server maps: a YAML file naming an image (PGM or PNG) and how to read it, exactly as Nav2's
//! map_server does (`nav2_map_server/src/map_io.cpp`):
//!
//! - shade = mean of the colour channels / 255; p = 1 - shade, or shade when `negate` is set;
//! - trinary (default): p > occupied_thresh → 100, p < free_thresh → 0, else unknown (-1);
//! - scale: as trinary at the ends, in between rint((p - free) / (occ - free) * 100),
//!   transparent pixels unknown;
//! - raw: the pixel value itself when 0..=100, else unknown;
//! - image row 0 is the top of the map: rows are flipped so grid row 0 is the bottom.

use std::path::{Path, PathBuf};

use serde::Deserialize;

use crate::{FREE, Grid, GridError, OCCUPIED, Origin, UNKNOWN};

/// How pixel values become cell values.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Mode {
    /// Free, occupied or unknown.
    Trinary,
    /// Free and occupied at the ends, probabilities in between.
    Scale,
    /// The pixel value is the cell value.
    Raw,
}

/// The map YAML's fields.
#[derive(Debug, Clone, PartialEq)]
pub struct MapMetadata {
    /// The image file, resolved against the YAML's folder.
    pub image: PathBuf,
    /// Cell edge, m.
    pub resolution_m: f64,
    /// Pose of the lower-left pixel's corner.
    pub origin: Origin,
    /// Whether white means occupied.
    pub negate: bool,
    /// Occupancy probability above which a cell is occupied.
    pub occupied_thresh: f64,
    /// Occupancy probability below which a cell is free.
    pub free_thresh: f64,
    /// How pixels are read.
    pub mode: Mode,
}

#[derive(Deserialize)]
struct RawYaml {
    image: Option<String>,
    resolution: Option<f64>,
    origin: Option<Vec<f64>>,
    negate: Option<serde_yaml_ng::Value>,
    occupied_thresh: Option<f64>,
    free_thresh: Option<f64>,
    mode: Option<Mode>,
}

/// Reads a map YAML (without loading its image).
pub fn read_metadata(yaml_path: &Path) -> Result<MapMetadata, GridError> {
    let text = std::fs::read_to_string(yaml_path).map_err(|e| GridError::io(yaml_path, e))?;
    parse_metadata(yaml_path, &text)
}

/// Parses the text of a map YAML; `yaml_path` names it in errors and resolves the image's path.
pub fn parse_metadata(yaml_path: &Path, text: &str) -> Result<MapMetadata, GridError> {
    let raw: RawYaml = serde_yaml_ng::from_str(text).map_err(|e| {
        let location = e
            .location()
            .map(|l| format!("line {}", l.line()))
            .unwrap_or_else(|| "document".into());
        GridError::format(yaml_path, location, e.to_string())
    })?;
    let missing = |field: &str| GridError::format(yaml_path, format!("field {field}"), "missing");
    let image = raw.image.ok_or_else(|| missing("image"))?;
    let resolution_m = raw.resolution.ok_or_else(|| missing("resolution"))?;
    if !(resolution_m.is_finite() && resolution_m > 0.0) {
        return Err(GridError::format(
            yaml_path,
            "field resolution",
            format!("must be a positive number of metres per cell, got {resolution_m}"),
        ));
    }
    let origin = raw.origin.ok_or_else(|| missing("origin"))?;
    if origin.len() != 3 || !origin.iter().all(|v| v.is_finite()) {
        return Err(GridError::format(
            yaml_path,
            "field origin",
            format!("must be [x, y, yaw] of finite numbers, got {origin:?}"),
        ));
    }
    let negate = match raw.negate {
        None => false,
        Some(serde_yaml_ng::Value::Bool(b)) => b,
        Some(serde_yaml_ng::Value::Number(n)) if n.as_i64() == Some(0) => false,
        Some(serde_yaml_ng::Value::Number(n)) if n.as_i64() == Some(1) => true,
        Some(other) => {
            return Err(GridError::format(
                yaml_path,
                "field negate",
                format!("must be 0, 1, true or false, got {other:?}"),
            ));
        }
    };
    let occupied_thresh = raw
        .occupied_thresh
        .ok_or_else(|| missing("occupied_thresh"))?;
    let free_thresh = raw.free_thresh.ok_or_else(|| missing("free_thresh"))?;
    for (field, v) in [
        ("occupied_thresh", occupied_thresh),
        ("free_thresh", free_thresh),
    ] {
        if !(0.0..=1.0).contains(&v) {
            return Err(GridError::format(
                yaml_path,
                format!("field {field}"),
                format!("must be within [0, 1], got {v}"),
            ));
        }
    }
    if free_thresh > occupied_thresh {
        return Err(GridError::format(
            yaml_path,
            "field free_thresh",
            format!("{free_thresh} is above occupied_thresh {occupied_thresh}"),
        ));
    }
    let base = yaml_path.parent().unwrap_or(Path::new("."));
    Ok(MapMetadata {
        image: base.join(image),
        resolution_m,
        origin: Origin {
            x_m: origin[0],
            y_m: origin[1],
            yaw_rad: origin[2],
        },
        negate,
        occupied_thresh,
        free_thresh,
        mode: raw.mode.unwrap_or(Mode::Trinary),
    })
}

/// An image as map_server sees it: per pixel the mean of the colour channels (0..=255) and opacity.
struct Image {
    width: usize,
    height: usize,
    /// Row-major from the top-left.
    shade: Vec<u8>,
    opaque: Vec<bool>,
}

/// Loads a ROS map: the YAML and the image it names.
pub fn load(yaml_path: &Path) -> Result<Grid, GridError> {
    let meta = read_metadata(yaml_path)?;
    let bytes = std::fs::read(&meta.image).map_err(|e| GridError::io(&meta.image, e))?;
    to_grid(&meta, &decode_image(&meta.image, &bytes)?)
}

/// A ROS map from the text of its YAML and the bytes of the image it names, as [`load`] reads them
/// from files (`yaml_path` names the YAML in errors; the image is named by the YAML's `image`).
pub fn from_bytes(yaml_path: &Path, yaml: &str, image: &[u8]) -> Result<Grid, GridError> {
    let meta = parse_metadata(yaml_path, yaml)?;
    to_grid(&meta, &decode_image(&meta.image, image)?)
}

fn to_grid(meta: &MapMetadata, image: &Image) -> Result<Grid, GridError> {
    let mut cells = vec![UNKNOWN; image.width * image.height];
    for row_top in 0..image.height {
        let row = image.height - 1 - row_top;
        for col in 0..image.width {
            let i = row_top * image.width + col;
            cells[row * image.width + col] = cell_value(meta, image.shade[i], image.opaque[i]);
        }
    }
    Grid::new(
        image.width,
        image.height,
        meta.resolution_m,
        meta.origin,
        cells,
    )
}

fn cell_value(meta: &MapMetadata, shade: u8, opaque: bool) -> i8 {
    let s = f64::from(shade) / 255.0;
    let p = if meta.negate { s } else { 1.0 - s };
    match meta.mode {
        Mode::Trinary => {
            if meta.occupied_thresh < p {
                OCCUPIED
            } else if p < meta.free_thresh {
                FREE
            } else {
                UNKNOWN
            }
        }
        Mode::Scale => {
            if !opaque {
                UNKNOWN
            } else if meta.occupied_thresh < p {
                OCCUPIED
            } else if p < meta.free_thresh {
                FREE
            } else {
                ((p - meta.free_thresh) / (meta.occupied_thresh - meta.free_thresh) * 100.0)
                    .round_ties_even() as i8
            }
        }
        Mode::Raw => {
            if shade <= OCCUPIED as u8 {
                shade as i8
            } else {
                UNKNOWN
            }
        }
    }
}

/// The image in `bytes` (PGM or PNG, told by its magic number); `path` names it in errors.
fn decode_image(path: &Path, bytes: &[u8]) -> Result<Image, GridError> {
    if bytes.starts_with(b"P5") || bytes.starts_with(b"P2") {
        read_pgm(path, bytes)
    } else if bytes.starts_with(b"\x89PNG") {
        read_png(path, bytes)
    } else {
        Err(GridError::format(
            path,
            "header",
            "not a PGM (P5/P2) or PNG image",
        ))
    }
}

/// PGM, binary (P5) or ASCII (P2), with `#` comments in the header; maxval up to 65535 scaled to 0..=255.
fn read_pgm(path: &Path, bytes: &[u8]) -> Result<Image, GridError> {
    let binary = bytes.starts_with(b"P5");
    let mut pos = 2;
    let mut header = [0usize; 3];
    for (k, name) in ["width", "height", "maxval"].iter().enumerate() {
        loop {
            while pos < bytes.len() && bytes[pos].is_ascii_whitespace() {
                pos += 1;
            }
            if pos < bytes.len() && bytes[pos] == b'#' {
                while pos < bytes.len() && bytes[pos] != b'\n' {
                    pos += 1;
                }
            } else {
                break;
            }
        }
        let start = pos;
        while pos < bytes.len() && bytes[pos].is_ascii_digit() {
            pos += 1;
        }
        header[k] = std::str::from_utf8(&bytes[start..pos])
            .ok()
            .and_then(|s| s.parse().ok())
            .ok_or_else(|| GridError::format(path, "header", format!("bad or missing {name}")))?;
    }
    let [width, height, maxval] = header;
    if width == 0 || height == 0 || maxval == 0 || maxval > 65535 {
        return Err(GridError::format(
            path,
            "header",
            format!("unusable size {width}x{height} or maxval {maxval}"),
        ));
    }
    // A header's sizes are untrusted: a product that wraps would pass the length checks below with a
    // few bytes and leave the grid indexing pixels that are not there.
    let wide = maxval > 255;
    let need = width
        .checked_mul(height)
        .and_then(|n| n.checked_mul(if binary && wide { 2 } else { 1 }))
        .filter(|need| need.checked_add(pos + 1).is_some())
        .ok_or_else(|| {
            GridError::format(
                path,
                "header",
                format!("size {width}x{height} is too large to address"),
            )
        })?;
    let n = width * height;
    let scale = |v: usize| ((v.min(maxval) * 255 + maxval / 2) / maxval) as u8;
    let shade: Vec<u8> = if binary {
        pos += 1; // the single whitespace after maxval
        let data = bytes.get(pos..pos + need).ok_or_else(|| {
            GridError::format(
                path,
                "pixel data",
                format!(
                    "{} bytes of pixels for a {width}x{height} image that needs {need}",
                    bytes.len().saturating_sub(pos)
                ),
            )
        })?;
        if wide {
            data.chunks_exact(2)
                .map(|c| scale(usize::from(u16::from_be_bytes([c[0], c[1]]))))
                .collect()
        } else if maxval == 255 {
            data.to_vec()
        } else {
            data.iter().map(|&v| scale(usize::from(v))).collect()
        }
    } else {
        let text = std::str::from_utf8(&bytes[pos..])
            .map_err(|_| GridError::format(path, "pixel data", "P2 data is not ASCII"))?;
        let values: Result<Vec<u8>, _> = text
            .split_ascii_whitespace()
            .take(n)
            .map(|t| t.parse::<usize>().map(scale))
            .collect();
        let values =
            values.map_err(|_| GridError::format(path, "pixel data", "non-numeric P2 value"))?;
        if values.len() != n {
            return Err(GridError::format(
                path,
                "pixel data",
                format!("{} pixels for a {width}x{height} image", values.len()),
            ));
        }
        values
    };
    Ok(Image {
        width,
        height,
        opaque: vec![true; shade.len()],
        shade,
    })
}

fn read_png(path: &Path, bytes: &[u8]) -> Result<Image, GridError> {
    let bad = |e: &dyn std::fmt::Display| GridError::format(path, "png", e.to_string());
    let mut decoder = png::Decoder::new(std::io::Cursor::new(bytes));
    decoder.set_transformations(png::Transformations::normalize_to_color8());
    let mut reader = decoder.read_info().map_err(|e| bad(&e))?;
    // The header's size is untrusted and the pixels are compressed, so the file's length bounds
    // nothing: refuse what no grid may hold before allocating a buffer for it.
    let (w, h) = reader.info().size();
    if u64::from(w) * u64::from(h) > crate::MAX_CELLS as u64 {
        return Err(GridError::format(
            path,
            "png",
            format!(
                "{w}x{h} pixels, more than the {} cells a grid may hold",
                crate::MAX_CELLS
            ),
        ));
    }
    let size = reader
        .output_buffer_size()
        .ok_or_else(|| GridError::format(path, "png", "image too large"))?;
    let mut buf = vec![0; size];
    let info = reader.next_frame(&mut buf).map_err(|e| bad(&e))?;
    let (width, height) = (info.width as usize, info.height as usize);
    let channels = info.color_type.samples();
    let has_alpha = matches!(
        info.color_type,
        png::ColorType::GrayscaleAlpha | png::ColorType::Rgba
    );
    let colour = if has_alpha { channels - 1 } else { channels };
    let mut shade = Vec::with_capacity(width * height);
    let mut opaque = Vec::with_capacity(width * height);
    for row in 0..height {
        let line = &buf[row * info.line_size..row * info.line_size + width * channels];
        for px in line.chunks_exact(channels) {
            let sum: u32 = px[..colour].iter().map(|&v| u32::from(v)).sum();
            shade.push(((sum + colour as u32 / 2) / colour as u32) as u8);
            opaque.push(!has_alpha || px[channels - 1] == 255);
        }
    }
    Ok(Image {
        width,
        height,
        shade,
        opaque,
    })
}

/// Saves `grid` as `<stem>.yaml` + `<stem>.pgm` in a form [`load`] reads back cell for cell: trinary
/// (free 254, occupied 0, unknown 205, thresholds 0.65 / 0.196, as ROS map_saver writes) when every cell
/// is -1, 0 or 100, raw otherwise.
/// Returns the YAML's path.
pub fn save(grid: &Grid, yaml_path: &Path) -> Result<PathBuf, GridError> {
    let trinary = grid
        .cells()
        .iter()
        .all(|&v| v == UNKNOWN || v == FREE || v == OCCUPIED);
    let pgm_path = yaml_path.with_extension("pgm");
    let (w, h) = (grid.width(), grid.height());
    let mut pgm = format!("P5\n# bvip-grid\n{w} {h}\n255\n").into_bytes();
    pgm.reserve(w * h);
    for row_top in 0..h {
        let row = h - 1 - row_top;
        for &v in &grid.cells()[row * w..(row + 1) * w] {
            pgm.push(match (trinary, v) {
                (true, FREE) => 254,
                (true, OCCUPIED) => 0,
                (true, _) => 205,
                (false, UNKNOWN) => 255,
                (false, v) => v as u8,
            });
        }
    }
    std::fs::write(&pgm_path, pgm).map_err(|e| GridError::io(&pgm_path, e))?;
    let o = grid.origin();
    let image = pgm_path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let yaml = format!(
        "image: {image}\nmode: {}\nresolution: {}\norigin: [{}, {}, {}]\nnegate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.196\n",
        if trinary { "trinary" } else { "raw" },
        grid.resolution_m(),
        o.x_m,
        o.y_m,
        o.yaw_rad
    );
    std::fs::write(yaml_path, yaml).map_err(|e| GridError::io(yaml_path, e))?;
    Ok(yaml_path.to_path_buf())
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::Write;

    fn write(dir: &Path, name: &str, bytes: &[u8]) -> PathBuf {
        let p = dir.join(name);
        std::fs::File::create(&p).unwrap().write_all(bytes).unwrap();
        p
    }

    const YAML: &str = "image: m.pgm\nresolution: 0.5\norigin: [1.0, 2.0, 0.0]\nnegate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.196\n";

    #[test]
    fn trinary_scale_raw_and_negate() {
        let dir = tempfile::tempdir().unwrap();
        // 2x2, top row: black, white; bottom row: grey 205, mid 128.
        write(dir.path(), "m.pgm", b"P5\n2 2\n255\n\x00\xff\xcd\x80");
        let y = write(dir.path(), "m.yaml", YAML.as_bytes());
        let g = load(&y).unwrap();
        assert_eq!(g.cells(), &[UNKNOWN, UNKNOWN, OCCUPIED, FREE]);
        let y = write(
            dir.path(),
            "s.yaml",
            format!("{YAML}mode: scale\n").as_bytes(),
        );
        let g = load(&y).unwrap();
        // 128: p = 0.498 -> rint((0.498 - 0.196) / (0.65 - 0.196) * 100) = 67.
        assert_eq!(g.cells(), &[0, 67, OCCUPIED, FREE]);
        let y = write(
            dir.path(),
            "n.yaml",
            YAML.replace("negate: 0", "negate: 1").as_bytes(),
        );
        let g = load(&y).unwrap();
        assert_eq!(g.cells(), &[OCCUPIED, UNKNOWN, FREE, OCCUPIED]);
        write(dir.path(), "r.pgm", b"P5\n2 1\n255\n\x00\x64");
        let y = write(
            dir.path(),
            "r.yaml",
            YAML.replace("m.pgm", "r.pgm")
                .replace("negate: 0", "mode: raw")
                .as_bytes(),
        );
        assert_eq!(load(&y).unwrap().cells(), &[0, 100]);
    }

    #[test]
    fn ascii_pgm_and_png_read_like_binary() {
        let dir = tempfile::tempdir().unwrap();
        write(
            dir.path(),
            "m.pgm",
            b"P2\n# comment\n2 2\n255\n0 255\n205 128\n",
        );
        let y = write(dir.path(), "m.yaml", YAML.as_bytes());
        let ascii = load(&y).unwrap();
        let png_path = dir.path().join("m.png");
        {
            let f = std::fs::File::create(&png_path).unwrap();
            let mut enc = png::Encoder::new(f, 2, 2);
            enc.set_color(png::ColorType::Grayscale);
            enc.set_depth(png::BitDepth::Eight);
            enc.write_header()
                .unwrap()
                .write_image_data(&[0, 255, 205, 128])
                .unwrap();
        }
        let y = write(
            dir.path(),
            "p.yaml",
            YAML.replace("m.pgm", "m.png").as_bytes(),
        );
        assert_eq!(load(&y).unwrap(), ascii);
    }

    #[test]
    fn bad_files_name_file_and_field() {
        let dir = tempfile::tempdir().unwrap();
        write(dir.path(), "m.pgm", b"P5\n2 2\n255\n\x00\xff\xcd");
        let cases = [
            (YAML.to_owned(), "pixel data"),
            (YAML.replace("m.pgm", "gone.pgm"), "gone.pgm"),
            (
                YAML.replace("occupied_thresh: 0.65", "occupied_thresh: 1.5"),
                "occupied_thresh",
            ),
            (
                YAML.replace("free_thresh: 0.196", "free_thresh: 0.9"),
                "free_thresh",
            ),
            (
                YAML.replace("resolution: 0.5", "resolution: -1"),
                "resolution",
            ),
            (
                YAML.replace("origin: [1.0, 2.0, 0.0]", "origin: [1.0, 2.0]"),
                "origin",
            ),
            (YAML.replace("image: m.pgm\n", ""), "image"),
            (YAML.replace("negate: 0", "negate: maybe"), "negate"),
            (format!("{YAML}mode: fuzzy\n"), "line"),
        ];
        for (text, needle) in cases {
            let y = write(dir.path(), "bad.yaml", text.as_bytes());
            let err = load(&y).unwrap_err().to_string();
            assert!(err.contains(needle), "{text:?}: {err}");
            assert!(err.contains(".yaml") || err.contains(".pgm"), "{err}");
        }
        write(dir.path(), "h.pgm", b"P5\nx 2\n255\n");
        let y = write(
            dir.path(),
            "h.yaml",
            YAML.replace("m.pgm", "h.pgm").as_bytes(),
        );
        let err = load(&y).unwrap_err().to_string();
        assert!(err.contains("h.pgm") && err.contains("header"), "{err}");
        // Sizes whose product wraps: 2^32 x 2^32 pixels, 2^32 x 2^31 of two bytes (both to 0 bytes,
        // which a few bytes of data would pass), a P2 row of 2^64 - 1. Refused by the header.
        for header in [
            &b"P5\n4294967296 4294967296\n255\n"[..],
            &b"P5\n4294967296 2147483648\n65535\n"[..],
            &b"P2\n18446744073709551615 2\n255\n0 0\n"[..],
        ] {
            write(dir.path(), "h.pgm", header);
            let err = load(&y).unwrap_err().to_string();
            assert!(err.contains("h.pgm") && err.contains("too large"), "{err}");
        }
    }

    #[test]
    fn a_png_claiming_more_cells_than_a_grid_may_hold_is_refused_before_decoding() {
        // A real header for 100000 x 100000 pixels (10^10 cells) and an empty IDAT: a few dozen
        // bytes that would otherwise ask for a 10 GB buffer.
        let mut bytes = Vec::new();
        {
            let mut enc = png::Encoder::new(&mut bytes, 100_000, 100_000);
            enc.set_color(png::ColorType::Grayscale);
            enc.set_depth(png::BitDepth::Eight);
            let mut writer = enc.write_header().unwrap();
            writer.write_chunk(png::chunk::IDAT, &[]).unwrap();
        }
        let yaml = YAML.replace("m.pgm", "big.png");
        let err = from_bytes(Path::new("big.yaml"), &yaml, &bytes)
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("big.png") && err.contains("100000x100000") && err.contains("cells"),
            "{err}"
        );
    }

    #[test]
    fn from_bytes_reads_as_load_does() {
        let dir = tempfile::tempdir().unwrap();
        let pgm = b"P5\n2 2\n255\n\x00\xff\xcd\x80";
        write(dir.path(), "m.pgm", pgm);
        let y = write(dir.path(), "m.yaml", YAML.as_bytes());
        assert_eq!(from_bytes(&y, YAML, pgm).unwrap(), load(&y).unwrap());
        let err = from_bytes(&y, YAML, b"GIF89a").unwrap_err().to_string();
        assert!(err.contains("m.pgm"), "{err}");
    }

    #[test]
    fn scale_values_round_trip_through_raw() {
        let dir = tempfile::tempdir().unwrap();
        let g = Grid::new(3, 1, 0.1, Origin::default(), vec![UNKNOWN, 42, 100]).unwrap();
        let y = save(&g, &dir.path().join("g.yaml")).unwrap();
        assert_eq!(load(&y).unwrap(), g);
    }
}
