//! ESRI ASCII grids (`.asc`, as FARSITE, FlamMap, QGIS and GDAL read them): the fire
//! snapshots firefleet writes, and rasters a user hands in (fuel maps).
//!
//! Coordinates are the terrain's own metres (x east, y north, origin at the south-west
//! corner). The reader treats its input as untrusted: the grid size is bounded before
//! anything is allocated, and every error names the line.

use std::collections::HashMap;
use std::fmt::Write as _;
use std::io::{self, Write};

use crate::limits::MAX_GRID_SIDE_CELLS;

/// `NODATA_value` of the grids firefleet writes (no cell is ever written with it).
pub const NODATA: i32 = -9999;

/// Writes an ESRI ASCII grid of `cols × rows` square cells of side `cell_m`, lower-left
/// corner at `(xll, yll)`. `value(ix, iy)` is the cell at column `ix` (along +x) and row `iy`
/// (along +y); the file lists rows from north (the largest `iy`) to south, as the format
/// requires.
pub fn write_asc(
    out: &mut impl Write,
    cols: usize,
    rows: usize,
    cell_m: f64,
    (xll, yll): (f64, f64),
    value: impl Fn(usize, usize) -> u8,
) -> io::Result<()> {
    writeln!(out, "ncols        {cols}")?;
    writeln!(out, "nrows        {rows}")?;
    writeln!(out, "xllcorner    {xll}")?;
    writeln!(out, "yllcorner    {yll}")?;
    writeln!(out, "cellsize     {cell_m}")?;
    writeln!(out, "NODATA_value {NODATA}")?;
    let mut line = String::with_capacity(2 * cols + 1);
    for iy in (0..rows).rev() {
        line.clear();
        for ix in 0..cols {
            if ix > 0 {
                line.push(' ');
            }
            let v = value(ix, iy);
            if v < 10 {
                line.push((b'0' + v) as char);
            } else {
                let _ = write!(line, "{v}");
            }
        }
        line.push('\n');
        out.write_all(line.as_bytes())?;
    }
    Ok(())
}

/// An ESRI ASCII grid read back: `values[iy * cols + ix]`, row `iy = 0` the southernmost.
/// NODATA cells hold NaN (4 bytes a cell: a 4096² grid is 64 MiB).
#[derive(Clone, Debug, PartialEq)]
pub struct AscGrid {
    pub cols: usize,
    pub rows: usize,
    pub xll: f64,
    pub yll: f64,
    pub cell_m: f64,
    pub values: Vec<f32>,
}

impl AscGrid {
    pub fn get(&self, ix: usize, iy: usize) -> Option<f32> {
        let v = self.values[iy * self.cols + ix];
        (!v.is_nan()).then_some(v)
    }

    /// The cell as a snapshot code (0..=4), or -1 for NODATA.
    pub fn code(&self, ix: usize, iy: usize) -> i32 {
        self.get(ix, iy).map(|v| v as i32).unwrap_or(-1)
    }
}

/// Why a grid could not be read; `line` and `column` (in characters) are 1-based. The
/// message says what is wrong, never the bytes found: the file may be anything a user named
/// by mistake (`/etc/shadow`, `/proc/self/environ`), and errors are printed.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[error("line {line}, column {column}: {message}")]
pub struct AscError {
    pub line: usize,
    pub column: usize,
    pub message: String,
}

/// The header keys of the format (any case).
const HEADER_KEYS: [&str; 8] = [
    "ncols",
    "nrows",
    "xllcorner",
    "yllcorner",
    "xllcenter",
    "yllcenter",
    "cellsize",
    "nodata_value",
];

/// 1-based character column of `tok` (a slice of `line`).
fn column_of(line: &str, tok: &str) -> usize {
    let at = (tok.as_ptr() as usize).saturating_sub(line.as_ptr() as usize);
    line.get(..at).map_or(1, |s| s.chars().count() + 1)
}

/// Parses an ESRI ASCII grid (the header keys in any order and case; corner- or
/// centre-registered). At most [`MAX_GRID_SIDE_CELLS`] columns and rows.
pub fn read_asc(text: &str) -> Result<AscGrid, AscError> {
    let err = |line: usize, message: String| AscError {
        line,
        column: 1,
        message,
    };
    let at = |line: usize, column: usize, message: String| AscError {
        line,
        column,
        message,
    };
    let mut header: HashMap<String, f64> = HashMap::new();
    let mut lines = text.lines().enumerate().peekable();
    let mut header_end = 1;
    while let Some(&(i, line)) = lines.peek() {
        let mut it = line.split_whitespace();
        let Some(key) = it.next() else {
            lines.next();
            continue;
        };
        if !key.starts_with(|c: char| c.is_ascii_alphabetic()) {
            break;
        }
        let key_lc = key.to_ascii_lowercase();
        if !HEADER_KEYS.contains(&key_lc.as_str()) {
            return Err(at(
                i + 1,
                column_of(line, key),
                format!("not a header key (one of {})", HEADER_KEYS.join(", ")),
            ));
        }
        let Some(tok) = it.next() else {
            return Err(at(
                i + 1,
                line.chars().count() + 1,
                "a header line is a key and a number; the number is missing".into(),
            ));
        };
        let v: f64 = tok
            .parse()
            .ok()
            .filter(|v: &f64| v.is_finite())
            .ok_or_else(|| {
                at(
                    i + 1,
                    column_of(line, tok),
                    "a header value must be a finite number".into(),
                )
            })?;
        header.insert(key_lc, v);
        lines.next();
        header_end = i + 2;
    }
    let get = |k: &str| {
        header
            .get(k)
            .copied()
            .ok_or_else(|| err(header_end, format!("no `{k}` in the header")))
    };
    let side = |k: &str| -> Result<usize, AscError> {
        let v = get(k)?;
        if !(v >= 1.0 && v <= MAX_GRID_SIDE_CELLS as f64 && v.fract() == 0.0) {
            return Err(err(
                header_end,
                format!("`{k}` must be a whole number in 1..={MAX_GRID_SIDE_CELLS}, found {v}"),
            ));
        }
        Ok(v as usize)
    };
    let (cols, rows) = (side("ncols")?, side("nrows")?);
    let cell_m = get("cellsize")?;
    if cell_m <= 0.0 {
        return Err(err(
            header_end,
            format!("`cellsize` must be > 0, found {cell_m}"),
        ));
    }
    // Centre-registered grids give the centre of the lower-left cell.
    let xll = match (header.get("xllcorner"), header.get("xllcenter")) {
        (Some(x), _) => *x,
        (None, Some(x)) => x - 0.5 * cell_m,
        _ => get("xllcorner")?,
    };
    let yll = match (header.get("yllcorner"), header.get("yllcenter")) {
        (Some(y), _) => *y,
        (None, Some(y)) => y - 0.5 * cell_m,
        _ => get("yllcorner")?,
    };
    let nodata = header.get("nodata_value").copied();
    let total = cols * rows; // both ≤ 4096: no overflow
    let mut values = vec![f32::NAN; total];
    let mut n = 0usize;
    for (i, line) in lines {
        for tok in line.split_whitespace() {
            if n >= total {
                return Err(err(i + 1, format!("more than {cols}×{rows} values")));
            }
            let v: f64 = tok.parse().map_err(|_| {
                at(
                    i + 1,
                    column_of(line, tok),
                    "a cell value must be a number".into(),
                )
            })?;
            let (row_from_north, ix) = (n / cols, n % cols);
            if Some(v) != nodata && v.is_finite() {
                values[(rows - 1 - row_from_north) * cols + ix] = v as f32;
            }
            n += 1;
        }
    }
    if n != total {
        return Err(err(
            text.lines().count().max(1),
            format!("{n} values for a {cols}×{rows} grid"),
        ));
    }
    Ok(AscGrid {
        cols,
        rows,
        xll,
        yll,
        cell_m,
        values,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_grid_round_trips_north_row_first() {
        let mut out = Vec::new();
        write_asc(&mut out, 3, 2, 2.0, (0.0, 0.0), |ix, iy| {
            (ix + 10 * iy) as u8
        })
        .unwrap();
        let text = String::from_utf8(out).unwrap();
        assert!(text.contains("10 11 12\n0 1 2\n"), "{text}");
        let g = read_asc(&text).unwrap();
        assert_eq!((g.cols, g.rows, g.cell_m), (3, 2, 2.0));
        assert_eq!(g.get(2, 1), Some(12.0));
        assert_eq!(g.code(0, 0), 0);
    }

    #[test]
    fn nodata_and_centre_registration_are_understood() {
        let g = read_asc(
            "ncols 2\nnrows 1\nxllcenter 0.5\nyllcenter 0.5\ncellsize 1\nNODATA_value -1\n-1 0.5\n",
        )
        .unwrap();
        assert_eq!((g.xll, g.yll), (0.0, 0.0));
        assert_eq!((g.get(0, 0), g.get(1, 0)), (None, Some(0.5)));
    }

    #[test]
    fn a_crafted_grid_is_refused_before_allocating() {
        for (text, needle) in [
            (
                "ncols 100000000\nnrows 100000000\nxllcorner 0\nyllcorner 0\ncellsize 1\n0\n",
                "ncols",
            ),
            (
                "ncols 2\nnrows 2\nxllcorner 0\nyllcorner 0\ncellsize 1\n0 0 0\n",
                "3 values",
            ),
            (
                "ncols 1\nnrows 1\nxllcorner 0\nyllcorner 0\ncellsize 1\n0 1\n",
                "more than",
            ),
            (
                "ncols 1\nnrows 1\nxllcorner 0\nyllcorner 0\ncellsize 1\nx\n",
                "line 6",
            ),
            (
                "ncols 1\nnrows 1\nxllcorner 0\ncellsize 1\n0\n",
                "yllcorner",
            ),
        ] {
            let e = read_asc(text).unwrap_err().to_string();
            assert!(e.contains(needle), "{text:?}: {e}");
        }
    }

    /// A file named by mistake is not echoed: the error says where (line, column) and what
    /// is wrong, never the bytes (a password hash, an environment variable).
    #[test]
    fn an_error_says_where_not_what_the_file_holds() {
        for (text, line, column) in [
            ("root:$6$hash:20228:0:99999:7:::\n", 1, 1),
            ("SECRET_TOKEN=hunter2\0HOME=/root\n", 1, 1),
            ("ncols 1\nnrows hunter2\n", 2, 7),
            (
                "ncols 2\nnrows 1\nxllcorner 0\nyllcorner 0\ncellsize 1\n0  hunter2\n",
                6,
                4,
            ),
        ] {
            let e = read_asc(text).unwrap_err();
            let shown = e.to_string();
            assert_eq!((e.line, e.column), (line, column), "{text:?}: {shown}");
            for secret in ["hunter2", "root", "hash", "SECRET", "/root"] {
                assert!(!shown.contains(secret), "{text:?}: {shown}");
            }
        }
    }
}
