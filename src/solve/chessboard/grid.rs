//! Grid assembly: grows a lattice of X-corner candidates from a seed along the corners' own edge directions
//! (linear / perspective extrapolation of the rows and columns), keeps it when it contains exactly one fully
//! populated `cols × rows` window whose squares alternate in colour, and orders it.
//!
//! Orientation (the 180° ambiguity): a board with an even number of squares along both sides (7 × 5 inner
//! corners ⇒ 8 × 6 squares) looks the same turned by 180°, so the image cannot tell its physical corners
//! apart. The corners are returned in the orientation in which the first row runs rightwards and the
//! columns run downwards in the image (the larger of `row_dir.u + col_dir.v` over the two readings), i.e.
//! the first corner is the top-left one *as seen in the image*, rows go down. The handedness is fixed: a
//! board seen from its front has rows × columns pointing into the image (u right, v down).

use std::collections::HashMap;

use super::candidates::{Candidate, MIN_CONTRAST};
use super::plane::Plane;

/// Tolerance on the predicted position of the next corner, as a fraction of the grid step.
const PREDICTION_TOL: f64 = 0.3;
/// Tolerance between an edge direction and the direction to the neighbour, rad.
const DIRECTION_TOL_RAD: f64 = 0.3;
/// Neighbour steps in pixels that the seed search accepts.
const MIN_STEP_PX: f64 = 3.0;
const MAX_STEP_PX: f64 = 120.0;
/// Seeds tried (strongest first) before giving up.
const MAX_SEEDS: usize = 60;

type Index = (i32, i32);

fn sub(a: [f64; 2], b: [f64; 2]) -> [f64; 2] {
    [a[0] - b[0], a[1] - b[1]]
}
fn add(a: [f64; 2], b: [f64; 2]) -> [f64; 2] {
    [a[0] + b[0], a[1] + b[1]]
}
fn norm(a: [f64; 2]) -> f64 {
    a[0].hypot(a[1])
}
fn scale(a: [f64; 2], s: f64) -> [f64; 2] {
    [a[0] * s, a[1] * s]
}

/// Whether one of the candidate's edges runs along `dir` (any length).
fn has_edge_along(c: &Candidate, dir: [f64; 2]) -> bool {
    let n = norm(dir);
    if n <= 0.0 {
        return false;
    }
    c.dirs
        .iter()
        .any(|e| ((e[0] * dir[1] - e[1] * dir[0]) / n).abs() < DIRECTION_TOL_RAD.sin())
}

struct Lattice<'a> {
    cands: &'a [Candidate],
    nodes: HashMap<Index, usize>,
    used: Vec<bool>,
}

impl Lattice<'_> {
    fn pos(&self, idx: Index) -> Option<[f64; 2]> {
        self.nodes.get(&idx).map(|&c| self.cands[c].pos)
    }

    fn insert(&mut self, idx: Index, cand: usize) {
        self.nodes.insert(idx, cand);
        self.used[cand] = true;
    }

    /// The unused candidate nearest to `pred` within `tol`, with an edge along `dir`.
    fn nearest(&self, pred: [f64; 2], tol: f64, dir: [f64; 2]) -> Option<usize> {
        let mut best: Option<(usize, f64)> = None;
        for (k, c) in self.cands.iter().enumerate() {
            if self.used[k] {
                continue;
            }
            let d = norm(sub(c.pos, pred));
            if d < tol && best.is_none_or(|(_, bd)| d < bd) && has_edge_along(c, dir) {
                best = Some((k, d));
            }
        }
        best.map(|(k, _)| k)
    }

    /// Predicted position of `idx + step` from the nodes already placed.
    fn predict(&self, idx: Index, step: Index) -> Option<([f64; 2], [f64; 2])> {
        let p = self.pos(idx)?;
        if let Some(prev) = self.pos((idx.0 - step.0, idx.1 - step.1)) {
            let mut d = sub(p, prev);
            if let Some(prev2) = self.pos((idx.0 - 2 * step.0, idx.1 - 2 * step.1)) {
                // Perspective shrinks (or grows) the step geometrically along a line.
                let ratio = (norm(d) / norm(sub(prev, prev2)).max(1e-9)).clamp(0.7, 1.4);
                d = scale(d, ratio);
            }
            return Some((add(p, d), d));
        }
        for side in [(step.1, step.0), (-step.1, -step.0)] {
            let a = self.pos((idx.0 + side.0, idx.1 + side.1));
            let b = self.pos((idx.0 + side.0 + step.0, idx.1 + side.1 + step.1));
            if let (Some(a), Some(b)) = (a, b) {
                let d = sub(b, a);
                return Some((add(p, d), d));
            }
        }
        None
    }

    fn grow(&mut self, max_extent: i32) {
        loop {
            let mut changed = false;
            let mut keys: Vec<Index> = self.nodes.keys().copied().collect();
            keys.sort_unstable();
            for idx in keys {
                for step in [(1, 0), (-1, 0), (0, 1), (0, -1)] {
                    let target = (idx.0 + step.0, idx.1 + step.1);
                    if self.nodes.contains_key(&target) || !self.within(target, max_extent) {
                        continue;
                    }
                    let Some((pred, d)) = self.predict(idx, step) else {
                        continue;
                    };
                    if let Some(c) = self.nearest(pred, PREDICTION_TOL * norm(d), d) {
                        self.insert(target, c);
                        changed = true;
                    }
                }
            }
            if !changed {
                break;
            }
        }
    }

    fn within(&self, target: Index, max_extent: i32) -> bool {
        let (mut lo, mut hi) = (target, target);
        for k in self.nodes.keys() {
            lo = (lo.0.min(k.0), lo.1.min(k.1));
            hi = (hi.0.max(k.0), hi.1.max(k.1));
        }
        hi.0 - lo.0 < max_extent && hi.1 - lo.1 < max_extent
    }
}

/// The nearest candidate to `from` along `±dir` whose own edges continue along the same line.
fn neighbour_along(cands: &[Candidate], from: usize, dir: [f64; 2]) -> Option<usize> {
    let p = cands[from].pos;
    let mut best: Option<(usize, f64)> = None;
    for (k, c) in cands.iter().enumerate() {
        if k == from {
            continue;
        }
        let d = sub(c.pos, p);
        let len = norm(d);
        if !(MIN_STEP_PX..=MAX_STEP_PX).contains(&len) {
            continue;
        }
        let cos = (d[0] * dir[0] + d[1] * dir[1]) / len;
        if cos > DIRECTION_TOL_RAD.cos()
            && best.is_none_or(|(_, b)| len < b)
            && has_edge_along(c, d)
        {
            best = Some((k, len));
        }
    }
    best.map(|(k, _)| k)
}

/// Finds the board: the corners row-major `[cols × rows]` in the documented orientation.
pub(super) fn assemble(
    cands: &[Candidate],
    cols: usize,
    rows: usize,
    image: &Plane,
) -> Option<Vec<[f64; 2]>> {
    let mut order: Vec<usize> = (0..cands.len()).collect();
    order.sort_by(|&a, &b| cands[b].response.total_cmp(&cands[a].response));
    let mut tried = vec![false; cands.len()];
    let max_extent = cols.max(rows) as i32 + 2;
    for &seed in order.iter().take(MAX_SEEDS) {
        if tried[seed] {
            continue;
        }
        tried[seed] = true;
        let mut lattice = Lattice {
            cands,
            nodes: HashMap::new(),
            used: vec![false; cands.len()],
        };
        lattice.insert((0, 0), seed);
        let s = cands[seed];
        let mut axes = 0;
        for (axis, e) in s.dirs.iter().enumerate() {
            let mut found = false;
            for sign in [1.0, -1.0] {
                let dir = scale(*e, sign);
                if let Some(n) = neighbour_along(cands, seed, dir) {
                    if lattice.used[n] {
                        continue;
                    }
                    let idx = if axis == 0 {
                        (sign as i32, 0)
                    } else {
                        (0, sign as i32)
                    };
                    lattice.insert(idx, n);
                    found = true;
                }
            }
            axes += found as usize;
        }
        if axes < 2 {
            continue;
        }
        lattice.grow(max_extent);
        for &c in lattice.nodes.values() {
            tried[c] = true;
        }
        if lattice.nodes.len() < cols * rows {
            continue;
        }
        if let Some(corners) = select_window(&lattice, cols, rows, image) {
            return Some(corners);
        }
    }
    None
}

/// The single fully populated `cols × rows` window of the lattice (either way round), colour-checked and
/// ordered; `None` when there is none or more than one.
fn select_window(
    lattice: &Lattice,
    cols: usize,
    rows: usize,
    image: &Plane,
) -> Option<Vec<[f64; 2]>> {
    let (mut lo, mut hi) = ((i32::MAX, i32::MAX), (i32::MIN, i32::MIN));
    for k in lattice.nodes.keys() {
        lo = (lo.0.min(k.0), lo.1.min(k.1));
        hi = (hi.0.max(k.0), hi.1.max(k.1));
    }
    let mut found: Option<Vec<[f64; 2]>> = None;
    let layouts: &[bool] = if cols == rows {
        &[false]
    } else {
        &[false, true]
    };
    for &transposed in layouts {
        let (ni, nj) = if transposed {
            (rows as i32, cols as i32)
        } else {
            (cols as i32, rows as i32)
        };
        for wj in lo.1..=hi.1 - nj + 1 {
            for wi in lo.0..=hi.0 - ni + 1 {
                let mut grid = Vec::with_capacity(cols * rows);
                for r in 0..rows as i32 {
                    for c in 0..cols as i32 {
                        let idx = if transposed {
                            (wi + r, wj + c)
                        } else {
                            (wi + c, wj + r)
                        };
                        match lattice.pos(idx) {
                            Some(p) => grid.push(p),
                            None => break,
                        }
                    }
                }
                if grid.len() != cols * rows {
                    continue;
                }
                if found.is_some() {
                    return None;
                }
                found = Some(grid);
            }
        }
    }
    let grid = found?;
    colours_alternate(&grid, cols, rows, image).then(|| orient(grid, cols, rows))
}

/// Every inner square differs from the mean in the chessboard's alternating sense.
fn colours_alternate(grid: &[[f64; 2]], cols: usize, rows: usize, image: &Plane) -> bool {
    let mut values = Vec::with_capacity((cols - 1) * (rows - 1));
    for r in 0..rows - 1 {
        for c in 0..cols - 1 {
            let q = [
                grid[r * cols + c],
                grid[r * cols + c + 1],
                grid[(r + 1) * cols + c],
                grid[(r + 1) * cols + c + 1],
            ];
            let centre = scale(q.iter().fold([0.0, 0.0], |a, &b| add(a, b)), 0.25);
            let Some(v) = image.sample(centre[0], centre[1]) else {
                return false;
            };
            values.push((if (r + c) % 2 == 0 { 1.0 } else { -1.0 }, v));
        }
    }
    let mean = values.iter().map(|(_, v)| v).sum::<f64>() / values.len() as f64;
    let signed: Vec<f64> = values.iter().map(|(s, v)| s * (v - mean)).collect();
    let margin = 0.25 * MIN_CONTRAST;
    signed.iter().all(|&t| t > margin) || signed.iter().all(|&t| t < -margin)
}

/// Reorders a row-major grid (rows along the lattice's second index) into the documented orientation.
fn orient(grid: Vec<[f64; 2]>, cols: usize, rows: usize) -> Vec<[f64; 2]> {
    let at = |g: &[[f64; 2]], c: usize, r: usize| g[r * cols + c];
    // Handedness: rows × columns must point into the image.
    let a = sub(at(&grid, 1, 0), at(&grid, 0, 0));
    let b = sub(at(&grid, 0, 1), at(&grid, 0, 0));
    let mut g = grid.clone();
    if a[0] * b[1] - a[1] * b[0] < 0.0 {
        for r in 0..rows {
            for c in 0..cols {
                g[r * cols + c] = at(&grid, c, rows - 1 - r);
            }
        }
    }
    let score = |g: &[[f64; 2]]| {
        let mut row = [0.0, 0.0];
        let mut col = [0.0, 0.0];
        for r in 0..rows {
            row = add(row, sub(at(g, cols - 1, r), at(g, 0, r)));
        }
        for c in 0..cols {
            col = add(col, sub(at(g, c, rows - 1), at(g, c, 0)));
        }
        row[0] / norm(row).max(1e-12) + col[1] / norm(col).max(1e-12)
    };
    let mut best = g.clone();
    let mut best_score = score(&g);
    let rotated: Vec<[f64; 2]> = (0..rows * cols).map(|k| g[rows * cols - 1 - k]).collect();
    if score(&rotated) > best_score {
        best_score = score(&rotated);
        best = rotated;
    }
    if cols == rows {
        // A square board also reads the same turned by 90°.
        for turn in [1usize, 3] {
            let mut t = g.clone();
            for r in 0..rows {
                for c in 0..cols {
                    t[r * cols + c] = if turn == 1 {
                        at(&g, r, cols - 1 - c)
                    } else {
                        at(&g, rows - 1 - r, c)
                    };
                }
            }
            if score(&t) > best_score {
                best_score = score(&t);
                best = t;
            }
        }
    }
    best
}
