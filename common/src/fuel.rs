//! Fuel maps (`[fire] fuel_map`): an ESRI ASCII grid whose values multiply the fire's spread
//! rates, 0 and NODATA unburnable (`docs/design.md` §3, "Fuel").
//!
//! The map is a file beside the scenario (its path relative to the scenario file) or one a
//! preset ships inside the binary (`builtin:NAME`). Its cell size and extent may differ from
//! the fire grid's: every fire cell takes the value of the map cell its centre falls in
//! (nearest-neighbour resampling), and a map that does not cover the whole terrain is
//! refused. A run copies the map into its run directory as [`RUN_DIR_FUEL_MAP`] and points its
//! resolved scenario there, so the run directory alone replays and resumes it.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use crate::rundir::{AscGrid, read_asc};

/// `fuel_map` values that name a map shipped in the binary start with this.
pub const BUILTIN_PREFIX: &str = "builtin:";

/// The name a run gives its copy of the fuel map, beside its `scenario.toml`.
pub const RUN_DIR_FUEL_MAP: &str = "fuel_map.asc";

/// Largest fuel map file read (a 4096² grid of short values is well below).
pub const MAX_FUEL_MAP_BYTES: u64 = 512 << 20;

/// Largest multiplier a fuel map may hold: beyond it a value is a mistake, not a fuel.
pub const MAX_FUEL_MULTIPLIER: f32 = 100.0;

/// The fuel maps the presets ship: (name after `builtin:`, the file's text).
pub const BUILTIN_MAPS: &[(&str, &str)] = &[
    (
        "river-km2.asc",
        include_str!("../../examples/worlds/river-km2.asc"),
    ),
    (
        "river-small.asc",
        include_str!("../../examples/worlds/river-small.asc"),
    ),
];

/// A fuel map as read: the grid and the text it came from (copied into the run directory).
#[derive(Debug)]
pub struct LoadedFuel {
    pub grid: AscGrid,
    pub text: Arc<str>,
    /// The permission bits of the file it was read from (0o644 for a built-in map): the copy
    /// in the run directory gets the same, so a private map stays private.
    pub mode: u32,
}

/// The loaded map a scenario carries once it was read from a file or built from a preset. Not
/// part of the scenario's serialised form (the `fuel_map` key is): it compares equal to any
/// other, so a scenario read back equals the one written.
#[derive(Clone, Default)]
pub struct FuelData(pub Option<Arc<LoadedFuel>>);

impl PartialEq for FuelData {
    fn eq(&self, _: &Self) -> bool {
        true
    }
}

impl std::fmt::Debug for FuelData {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match &self.0 {
            Some(l) => write!(f, "FuelData({}×{})", l.grid.cols, l.grid.rows),
            None => write!(f, "FuelData(none)"),
        }
    }
}

/// Where a `fuel_map` value points, relative to `base_dir` (the scenario file's directory).
pub fn source_path(value: &str, base_dir: &Path) -> PathBuf {
    let p = Path::new(value);
    if p.is_absolute() {
        p.to_owned()
    } else {
        base_dir.join(p)
    }
}

/// Reads and checks the map `value` names (relative to `base_dir`): readable, a valid grid,
/// every value finite and in [0, [`MAX_FUEL_MULTIPLIER`]] (NODATA is unburnable). The error
/// names the file and, for a malformed grid, the line.
pub fn load(value: &str, base_dir: &Path) -> Result<LoadedFuel, String> {
    let (name, text, mode): (String, Arc<str>, u32) =
        if let Some(b) = value.strip_prefix(BUILTIN_PREFIX) {
            let Some((_, t)) = BUILTIN_MAPS.iter().find(|(n, _)| *n == b) else {
                return Err(format!(
                    "no built-in map `{b}` (built in: {})",
                    BUILTIN_MAPS
                        .iter()
                        .map(|(n, _)| format!("{BUILTIN_PREFIX}{n}"))
                        .collect::<Vec<_>>()
                        .join(", ")
                ));
            };
            (value.to_string(), Arc::from(*t), 0o644)
        } else {
            let path = source_path(value, base_dir);
            let shown = path.display().to_string();
            let (bytes, mode) = crate::bounded::read_with_mode(&path, MAX_FUEL_MAP_BYTES)
                .map_err(|e| format!("{shown}: cannot read: {e}"))?;
            let text = String::from_utf8(bytes).map_err(|e| {
                let upto = &e.as_bytes()[..e.utf8_error().valid_up_to()];
                let line = upto.iter().filter(|b| **b == b'\n').count() + 1;
                format!("{shown}: line {line}: not UTF-8 text")
            })?;
            (shown, Arc::from(text), mode)
        };
    let mut loaded = parse(&name, text)?;
    loaded.mode = mode;
    Ok(loaded)
}

/// Parses and checks a fuel map's text (`name` only names it in errors).
pub fn parse(name: &str, text: Arc<str>) -> Result<LoadedFuel, String> {
    let grid = read_asc(&text).map_err(|e| format!("{name}: {e}"))?;
    for iy in (0..grid.rows).rev() {
        for ix in 0..grid.cols {
            if let Some(v) = grid.get(ix, iy)
                && !(0.0..=MAX_FUEL_MULTIPLIER).contains(&v)
            {
                return Err(format!(
                    "{name}: the value {v} at column {}, row {} (from the north) is not a fuel \
                     multiplier in [0, {MAX_FUEL_MULTIPLIER}] (0 or NODATA: unburnable)",
                    ix + 1,
                    grid.rows - iy
                ));
            }
        }
    }
    Ok(LoadedFuel {
        grid,
        text,
        mode: 0o644,
    })
}

/// The map does not cover the terrain `width_m × height_m` (origin at its south-west corner):
/// what it covers, in words; `None` if it does.
pub fn coverage_gap(grid: &AscGrid, width_m: f64, height_m: f64) -> Option<String> {
    let (x1, y1) = (
        grid.xll + grid.cols as f64 * grid.cell_m,
        grid.yll + grid.rows as f64 * grid.cell_m,
    );
    let tol = 1e-9 * width_m.max(height_m) + 1e-9;
    let covers = grid.xll <= tol && grid.yll <= tol && x1 >= width_m - tol && y1 >= height_m - tol;
    (!covers).then(|| {
        format!(
            "the map covers x [{}, {x1}] × y [{}, {y1}] m, which does not cover the terrain \
             [0, {width_m}] × [0, {height_m}] m",
            grid.xll, grid.yll
        )
    })
}

/// The multiplier of the map cell the point `p` (metres) falls in (clamped to the map), 0 for
/// NODATA.
pub fn resample_at(grid: &AscGrid, p: [f64; 2]) -> f32 {
    grid.get(map_col(grid, p[0]), map_row(grid, p[1]))
        .unwrap_or(0.0)
}

fn map_col(grid: &AscGrid, x: f64) -> usize {
    (((x - grid.xll) / grid.cell_m).floor().max(0.0) as usize).min(grid.cols - 1)
}

fn map_row(grid: &AscGrid, y: f64) -> usize {
    (((y - grid.yll) / grid.cell_m).floor().max(0.0) as usize).min(grid.rows - 1)
}

/// The map resampled onto a fire grid of `cols × rows` cells of `cell_m`: per cell (row-major
/// from the south-west, `iy·cols + ix`), the multiplier of the map cell its centre falls in
/// (nearest neighbour); 0 for NODATA. The map must cover the grid ([`coverage_gap`]).
pub fn resample(grid: &AscGrid, cols: usize, rows: usize, cell_m: f64) -> Vec<f32> {
    let map_cols: Vec<usize> = (0..cols)
        .map(|ix| map_col(grid, (ix as f64 + 0.5) * cell_m))
        .collect();
    let mut out = Vec::with_capacity(cols * rows);
    for iy in 0..rows {
        let my = map_row(grid, (iy as f64 + 0.5) * cell_m);
        for &mx in &map_cols {
            out.push(grid.get(mx, my).unwrap_or(0.0));
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn grid(text: &str) -> AscGrid {
        read_asc(text).unwrap()
    }

    /// A 2×2 map of 5 m cells onto 1 m fire cells: each fire cell takes the map cell its
    /// centre falls in; NODATA becomes 0 (unburnable).
    #[test]
    fn nearest_resampling_takes_the_map_cell_under_each_centre() {
        let g = grid(
            "ncols 2\nnrows 2\nxllcorner 0\nyllcorner 0\ncellsize 5\nNODATA_value -9999\n\
             3 -9999\n1 0.5\n",
        );
        let m = resample(&g, 10, 10, 1.0);
        assert_eq!(m.len(), 100);
        assert_eq!(m[0], 1.0, "south-west");
        assert_eq!(m[4], 1.0);
        assert_eq!(m[5], 0.5, "south-east");
        assert_eq!(m[5 * 10], 3.0, "north-west");
        assert_eq!(m[99], 0.0, "north-east: NODATA is unburnable");
        // A coarser fire grid than the map: 4 m cells, centres at 2 and 6 m.
        let m = resample(&g, 2, 2, 4.0);
        assert_eq!(m, vec![1.0, 0.5, 3.0, 0.0]);
    }

    #[test]
    fn a_map_must_cover_the_terrain() {
        let g = grid("ncols 2\nnrows 2\nxllcorner 0\nyllcorner 0\ncellsize 5\n1 1\n1 1\n");
        assert_eq!(coverage_gap(&g, 10.0, 10.0), None);
        assert_eq!(
            coverage_gap(&g, 8.0, 10.0),
            None,
            "larger than needed is fine"
        );
        let e = coverage_gap(&g, 12.0, 10.0).unwrap();
        assert!(e.contains("[0, 10]") && e.contains("[0, 12]"), "{e}");
        let shifted = grid("ncols 2\nnrows 2\nxllcorner 1\nyllcorner 0\ncellsize 5\n1 1\n1 1\n");
        assert!(coverage_gap(&shifted, 10.0, 10.0).is_some());
    }

    #[test]
    fn bad_maps_are_refused_with_file_and_line() {
        let dir = std::env::temp_dir().join(format!("ff-fuel-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let e = load("missing.asc", &dir).unwrap_err();
        assert!(
            e.contains("missing.asc") && e.contains("cannot read"),
            "{e}"
        );
        std::fs::write(
            dir.join("bad.asc"),
            "ncols 2\nnrows 1\nxllcorner 0\nyllcorner 0\ncellsize 1\n1 x\n",
        )
        .unwrap();
        let e = load("bad.asc", &dir).unwrap_err();
        assert!(e.contains("bad.asc") && e.contains("line 6"), "{e}");
        std::fs::write(
            dir.join("neg.asc"),
            "ncols 2\nnrows 1\nxllcorner 0\nyllcorner 0\ncellsize 1\n1 -2\n",
        )
        .unwrap();
        let e = load("neg.asc", &dir).unwrap_err();
        assert!(e.contains("-2") && e.contains("column 2"), "{e}");
        assert!(
            load("builtin:nope.asc", &dir)
                .unwrap_err()
                .contains("built in")
        );
        for (name, _) in BUILTIN_MAPS {
            load(&format!("{BUILTIN_PREFIX}{name}"), &dir).unwrap();
        }
        let _ = std::fs::remove_dir_all(&dir);
    }
}
