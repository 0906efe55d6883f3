//! Fire snapshots a GIS tool opens: the cells as an ESRI ASCII grid (`.asc`, as FARSITE,
//! FlamMap, QGIS and GDAL read it) and the fire perimeter as GeoJSON.
//!
//! Coordinates are the terrain's own metres (x east, y north, origin at the terrain's
//! south-west corner), not longitude/latitude: a GIS shows them as a local projected plane.
//! Everything here is a pure writer (or reader) over plain data, so the formats are tested on
//! small hand-made grids; [`crate::record::Recorder`] decides when to take a snapshot.

use std::collections::HashMap;
use std::fmt::Write as _;
use std::io::{self, Write};

use firefleet_common::rundir::write_asc;

use crate::fire::grid::{CellState, FireGrid};
use crate::geometry;
use crate::sim::{Fire, World};

/// The value a cell has in the `.asc` grid: 0 unburnt, 1 burning, 2 burnt, 3 suppressed,
/// 4 unburnable (no fuel).
pub fn cell_code(s: CellState) -> u8 {
    s as u8
}

/// The fire grid's cells as an ESRI ASCII grid (codes of [`cell_code`]).
pub fn write_grid_asc(out: &mut impl Write, g: &FireGrid) -> io::Result<()> {
    write_asc(out, g.cols(), g.rows(), g.cell_m(), (0.0, 0.0), |ix, iy| {
        cell_code(g.state(ix as u32, iy as u32))
    })
}

/// The boundary of the cells where `inside(ix, iy)` holds, traced along cell edges: closed
/// rings of corner coordinates (in cells; corner `(i, j)` is at `(i·cell, j·cell)`), first
/// vertex repeated last, collinear vertices dropped. Outer rings run counter-clockwise and
/// holes clockwise (the region is always on the left). Cells that touch only at a corner
/// belong to separate rings.
pub fn trace_cells(
    cols: usize,
    rows: usize,
    inside: impl Fn(usize, usize) -> bool,
) -> Vec<Vec<[i64; 2]>> {
    let is_in = |ix: i64, iy: i64| {
        ix >= 0 && iy >= 0 && (ix as usize) < cols && (iy as usize) < rows && {
            inside(ix as usize, iy as usize)
        }
    };
    // Directed edges with the region on their left, in scan order (deterministic).
    let mut edges: Vec<([i64; 2], [i64; 2])> = Vec::new();
    for iy in 0..rows as i64 {
        for ix in 0..cols as i64 {
            if !is_in(ix, iy) {
                continue;
            }
            if !is_in(ix, iy - 1) {
                edges.push(([ix, iy], [ix + 1, iy]));
            }
            if !is_in(ix + 1, iy) {
                edges.push(([ix + 1, iy], [ix + 1, iy + 1]));
            }
            if !is_in(ix, iy + 1) {
                edges.push(([ix + 1, iy + 1], [ix, iy + 1]));
            }
            if !is_in(ix - 1, iy) {
                edges.push(([ix, iy + 1], [ix, iy]));
            }
        }
    }
    let mut from: HashMap<[i64; 2], Vec<usize>> = HashMap::with_capacity(edges.len());
    for (i, (a, _)) in edges.iter().enumerate() {
        from.entry(*a).or_default().push(i);
    }
    let dir = |i: usize| {
        let (a, b) = edges[i];
        [b[0] - a[0], b[1] - a[1]]
    };
    // Each edge's successor: the only edge leaving its end, or at a corner where two
    // regions touch, the left turn (which keeps the two apart).
    let next = |i: usize| {
        let out = &from[&edges[i].1];
        if out.len() == 1 {
            return out[0];
        }
        let d = dir(i);
        let left = [-d[1], d[0]];
        *out.iter().find(|&&j| dir(j) == left).unwrap_or(&out[0])
    };
    let mut used = vec![false; edges.len()];
    let mut rings = Vec::new();
    for start in 0..edges.len() {
        if used[start] {
            continue;
        }
        let mut ring: Vec<[i64; 2]> = Vec::new();
        let mut e = start;
        while !used[e] {
            used[e] = true;
            let n = next(e);
            if dir(n) != dir(e) {
                ring.push(edges[e].1);
            }
            e = n;
        }
        // Rotate so the ring starts at its first corner in scan order, then close it.
        if let Some(k) = ring
            .iter()
            .enumerate()
            .min_by_key(|(_, p)| (p[1], p[0]))
            .map(|(k, _)| k)
        {
            ring.rotate_left(k);
        }
        if let Some(&first) = ring.first() {
            ring.push(first);
            rings.push(ring);
        }
    }
    rings
}

/// Twice the signed area of a closed ring (positive: counter-clockwise).
pub fn signed_area2(ring: &[[f64; 2]]) -> f64 {
    let n = ring.len();
    (0..n)
        .map(|i| {
            let (a, b) = (ring[i], ring[(i + 1) % n]);
            a[0] * b[1] - b[0] * a[1]
        })
        .sum()
}

fn contains(ring: &[[f64; 2]], p: [f64; 2]) -> bool {
    let mut inside = false;
    let n = ring.len();
    for i in 0..n {
        let (a, b) = (ring[i], ring[(i + 1) % n]);
        if (a[1] > p[1]) != (b[1] > p[1]) {
            let x = a[0] + (p[1] - a[1]) / (b[1] - a[1]) * (b[0] - a[0]);
            if p[0] < x {
                inside = !inside;
            }
        }
    }
    inside
}

/// Polygons (outer ring, then its holes; every ring closed) of the cells where `inside`
/// holds, in metres.
pub fn cell_polygons(
    cols: usize,
    rows: usize,
    cell_m: f64,
    inside: impl Fn(usize, usize) -> bool,
) -> Vec<Vec<Vec<[f64; 2]>>> {
    let rings: Vec<Vec<[f64; 2]>> = trace_cells(cols, rows, inside)
        .into_iter()
        .map(|r| {
            r.into_iter()
                .map(|[i, j]| [i as f64 * cell_m, j as f64 * cell_m])
                .collect()
        })
        .collect();
    let (outer, holes): (Vec<_>, Vec<_>) = rings.into_iter().partition(|r| signed_area2(r) > 0.0);
    let mut polys: Vec<Vec<Vec<[f64; 2]>>> = outer.into_iter().map(|r| vec![r]).collect();
    for h in holes {
        // The cell just right of the hole's first edge is outside the region: the hole
        // belongs to the smallest outer ring around that cell.
        let (a, b) = (h[0], h[1]);
        let len = (b[0] - a[0]).hypot(b[1] - a[1]);
        let d = [(b[0] - a[0]) / len, (b[1] - a[1]) / len];
        let p = [
            a[0] + 0.5 * cell_m * (d[0] + d[1]),
            a[1] + 0.5 * cell_m * (d[1] - d[0]),
        ];
        let owner = polys
            .iter()
            .enumerate()
            .filter(|(_, poly)| contains(&poly[0], p))
            .min_by(|(_, x), (_, y)| signed_area2(&x[0]).total_cmp(&signed_area2(&y[0])))
            .map(|(k, _)| k);
        if let Some(k) = owner {
            polys[k].push(h);
        }
    }
    polys
}

/// A closed ring, counter-clockwise (GeoJSON's exterior orientation), from an open or closed
/// polyline.
pub fn closed_ccw(poly: &[[f64; 2]]) -> Vec<[f64; 2]> {
    let mut r: Vec<[f64; 2]> = poly.to_vec();
    if r.len() > 1 && r.first() == r.last() {
        r.pop();
    }
    if signed_area2(&r) < 0.0 {
        r.reverse();
    }
    if let Some(&first) = r.first() {
        r.push(first);
    }
    r
}

/// One GeoJSON Feature: a MultiPolygon of `polygons` (each: outer ring then holes, closed)
/// with the given properties (already-formatted JSON values).
pub fn feature_json(polygons: &[Vec<Vec<[f64; 2]>>], properties: &[(&str, String)]) -> String {
    let mut s = String::from("{\"type\":\"Feature\",\"properties\":{");
    for (k, (key, val)) in properties.iter().enumerate() {
        if k > 0 {
            s.push(',');
        }
        let _ = write!(s, "\"{key}\":{val}");
    }
    s.push_str("},\"geometry\":{\"type\":\"MultiPolygon\",\"coordinates\":[");
    for (i, poly) in polygons.iter().enumerate() {
        s.push_str(if i > 0 { ",[" } else { "[" });
        for (j, ring) in poly.iter().enumerate() {
            s.push_str(if j > 0 { ",[" } else { "[" });
            for (k, p) in ring.iter().enumerate() {
                if k > 0 {
                    s.push(',');
                }
                let _ = write!(s, "[{},{}]", num(p[0]), num(p[1]));
            }
            s.push(']');
        }
        s.push(']');
    }
    s.push_str("]}}");
    s
}

/// A number for JSON: millimetres are plenty, trailing zeros dropped, never NaN.
fn num(x: f64) -> String {
    if !x.is_finite() {
        return "null".into();
    }
    let mut t = format!("{x:.3}");
    while t.ends_with('0') {
        t.pop();
    }
    if t.ends_with('.') {
        t.pop();
    }
    if t == "-0" { "0".into() } else { t }
}

/// A FeatureCollection of the given features (from [`feature_json`]), one per line.
pub fn collection_json(features: &[String]) -> String {
    let mut s = String::from("{\"type\":\"FeatureCollection\",\"features\":[\n");
    for (i, f) in features.iter().enumerate() {
        s.push_str(f);
        s.push_str(if i + 1 < features.len() { ",\n" } else { "\n" });
    }
    s.push_str("]}\n");
    s
}

/// The fire's perimeter as a GeoJSON FeatureCollection: for the grid, the outline of the
/// affected cells (`"region":"affected"`) and of the burning cells (`"region":"burning"`);
/// for the envelope model its polygons, for a static ellipse the sampled ellipse
/// (`"region":"front"`).
pub fn fire_geojson(w: &World) -> String {
    let t = w.sim_time_s();
    let props = |region: &str, model: &str| {
        vec![
            ("tick", w.tick().to_string()),
            ("sim_time_s", num(t)),
            ("model", format!("\"{model}\"")),
            ("region", format!("\"{region}\"")),
            ("units", "\"m\"".to_string()),
        ]
    };
    let features = match w.fire() {
        Fire::Grid(g) => {
            let (c, r, m) = (g.cols(), g.rows(), g.cell_m());
            let st = |ix: usize, iy: usize| g.state(ix as u32, iy as u32);
            let affected = cell_polygons(c, r, m, |ix, iy| {
                matches!(
                    st(ix, iy),
                    CellState::Burning | CellState::Burnt | CellState::Suppressed
                )
            });
            let burning = cell_polygons(c, r, m, |ix, iy| st(ix, iy) == CellState::Burning);
            vec![
                feature_json(&affected, &props("affected", "grid")),
                feature_json(&burning, &props("burning", "grid")),
            ]
        }
        Fire::Envelope(f) => {
            let polys: Vec<Vec<Vec<[f64; 2]>>> = f
                .polygons()
                .iter()
                .filter(|p| p.len() >= 3)
                .map(|p| vec![closed_ccw(p)])
                .collect();
            vec![feature_json(&polys, &props("front", "envelope"))]
        }
        Fire::Static(el) => {
            let ring = closed_ccw(&geometry::ellipse_polyline(el, 256));
            vec![feature_json(
                &[vec![ring]],
                &props("front", "static-ellipse"),
            )]
        }
    };
    collection_json(&features)
}

#[cfg(test)]
mod tests {
    use super::*;
    use firefleet_common::rundir::read_asc;

    fn asc_of(cols: usize, rows: usize, v: impl Fn(usize, usize) -> u8) -> String {
        let mut out = Vec::new();
        write_asc(&mut out, cols, rows, 2.5, (0.0, 0.0), v).unwrap();
        String::from_utf8(out).unwrap()
    }

    #[test]
    fn asc_header_has_the_six_fields() {
        let text = asc_of(3, 2, |_, _| 0);
        let keys: Vec<&str> = text
            .lines()
            .take(6)
            .map(|l| l.split_whitespace().next().unwrap())
            .collect();
        assert_eq!(
            keys,
            [
                "ncols",
                "nrows",
                "xllcorner",
                "yllcorner",
                "cellsize",
                "NODATA_value"
            ]
        );
        assert!(text.lines().next().unwrap().ends_with(" 3"));
        assert!(text.lines().nth(1).unwrap().ends_with(" 2"));
        assert!(text.lines().nth(4).unwrap().ends_with(" 2.5"));
        assert_eq!(text.lines().count(), 6 + 2);
    }

    #[test]
    fn asc_rows_run_from_north_to_south() {
        // Value = 10·iy + ix would need two digits; use iy so each line is one row.
        let text = asc_of(3, 3, |ix, iy| (iy * 3 + ix) as u8);
        let body: Vec<&str> = text.lines().skip(6).collect();
        assert_eq!(body, ["6 7 8", "3 4 5", "0 1 2"]);
        let g = read_asc(&text).unwrap();
        assert_eq!((g.cols, g.rows, g.cell_m), (3, 3, 2.5));
        assert_eq!(g.code(0, 0), 0);
        assert_eq!(g.code(2, 0), 2);
        assert_eq!(g.code(0, 2), 6);
    }

    #[test]
    fn asc_round_trips_cell_codes_of_a_grid() {
        let text = asc_of(4, 3, |ix, iy| ((ix + iy) % 4) as u8);
        let g = read_asc(&text).unwrap();
        for iy in 0..3 {
            for ix in 0..4 {
                assert_eq!(g.code(ix, iy), ((ix + iy) % 4) as i32);
            }
        }
        assert!(read_asc("ncols 2\nnrows 2\nxllcorner 0\nyllcorner 0\ncellsize 1\n0 0 0").is_err());
    }

    #[test]
    fn one_cell_is_a_closed_counter_clockwise_square() {
        let rings = trace_cells(3, 3, |ix, iy| (ix, iy) == (1, 1));
        assert_eq!(rings, vec![vec![[1, 1], [2, 1], [2, 2], [1, 2], [1, 1]]]);
    }

    #[test]
    fn a_block_drops_collinear_corners() {
        let rings = trace_cells(5, 5, |ix, iy| (1..4).contains(&ix) && (1..3).contains(&iy));
        assert_eq!(rings, vec![vec![[1, 1], [4, 1], [4, 3], [1, 3], [1, 1]]]);
    }

    #[test]
    fn a_ring_of_cells_has_a_hole_inside_its_polygon() {
        // 3×3 block with the centre missing.
        let polys = cell_polygons(5, 5, 1.0, |ix, iy| {
            (1..4).contains(&ix) && (1..4).contains(&iy) && (ix, iy) != (2, 2)
        });
        assert_eq!(polys.len(), 1);
        assert_eq!(polys[0].len(), 2, "outer ring and one hole");
        let (outer, hole) = (&polys[0][0], &polys[0][1]);
        assert!(signed_area2(outer) > 0.0 && signed_area2(hole) < 0.0);
        assert_eq!(signed_area2(outer), 2.0 * 9.0);
        assert_eq!(signed_area2(hole), -2.0);
        for r in &polys[0] {
            assert_eq!(r.first(), r.last(), "GeoJSON rings are closed");
        }
    }

    #[test]
    fn cells_touching_at_a_corner_are_separate_rings() {
        let rings = trace_cells(2, 2, |ix, iy| ix == iy);
        assert_eq!(rings.len(), 2);
        assert!(rings.iter().all(|r| r.len() == 5));
    }

    #[test]
    fn feature_is_valid_json_with_closed_rings() {
        let ring = closed_ccw(&[[0.0, 0.0], [0.0, 1.0], [1.0, 1.0], [1.0, 0.0]]);
        assert!(signed_area2(&ring) > 0.0, "turned counter-clockwise");
        let f = feature_json(&[vec![ring]], &[("sim_time_s", num(60.0))]);
        let text = collection_json(&[f]);
        let v: serde_json::Value = serde_json::from_str(&text).unwrap();
        assert_eq!(v["type"], "FeatureCollection");
        let feat = &v["features"][0];
        assert_eq!(feat["properties"]["sim_time_s"], 60);
        assert_eq!(feat["geometry"]["type"], "MultiPolygon");
        let r = feat["geometry"]["coordinates"][0][0].as_array().unwrap();
        assert_eq!(r.len(), 5);
        assert_eq!(r.first(), r.last());
    }

    #[test]
    fn numbers_are_short_and_finite() {
        assert_eq!(num(1.5), "1.5");
        assert_eq!(num(2.0), "2");
        assert_eq!(num(-0.0001), "0");
        assert_eq!(num(f64::NAN), "null");
    }
}
