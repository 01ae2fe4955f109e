//! Exact Euclidean distance transform in linear time (Felzenszwalb & Huttenlocher 2012): for every cell,
//! the distance from its centre to the centre of the nearest impassable cell.

use crate::Grid;

/// Squared distances are computed in cell units; cells with no obstacle anywhere get this.
const FAR: f64 = 1e15;

/// One-dimensional squared distance transform of `f` (lower envelope of parabolas), into `out`.
fn transform_1d(f: &[f64], out: &mut [f64], v: &mut [usize], z: &mut [f64]) {
    let n = f.len();
    let mut k = 0usize;
    v[0] = 0;
    z[0] = f64::NEG_INFINITY;
    z[1] = f64::INFINITY;
    for q in 1..n {
        let fq = f[q] + (q * q) as f64;
        loop {
            let p = v[k];
            let s = (fq - (f[p] + (p * p) as f64)) / (2.0 * (q as f64 - p as f64));
            if s <= z[k] {
                if k == 0 {
                    // The new parabola is lower everywhere to the left: it replaces the first one.
                    v[0] = q;
                    z[0] = f64::NEG_INFINITY;
                    z[1] = f64::INFINITY;
                    break;
                }
                k -= 1;
            } else {
                k += 1;
                v[k] = q;
                z[k] = s;
                z[k + 1] = f64::INFINITY;
                break;
            }
        }
    }
    k = 0;
    for (q, o) in out.iter_mut().enumerate() {
        while z[k + 1] < q as f64 {
            k += 1;
        }
        let d = q as f64 - v[k] as f64;
        *o = d * d + f[v[k]];
    }
}

/// Distance from each cell's centre to the nearest impassable cell's centre, in metres, row-major like
/// the grid's cells; `f32::INFINITY` everywhere when the grid has no impassable cell.
pub fn clearance_m(grid: &Grid) -> Vec<f32> {
    let (w, h) = (grid.width(), grid.height());
    let n = w.max(h);
    let mut g = vec![0.0f64; w * h];
    for (i, &c) in grid.cells().iter().enumerate() {
        g[i] = if Grid::is_passable_value(c) { FAR } else { 0.0 };
    }
    let (mut f, mut out) = (vec![0.0; n], vec![0.0; n]);
    let (mut v, mut z) = (vec![0usize; n], vec![0.0; n + 1]);
    // Columns, then rows.
    for col in 0..w {
        for row in 0..h {
            f[row] = g[row * w + col];
        }
        transform_1d(&f[..h], &mut out[..h], &mut v, &mut z);
        for row in 0..h {
            g[row * w + col] = out[row];
        }
    }
    for row in 0..h {
        f[..w].copy_from_slice(&g[row * w..(row + 1) * w]);
        transform_1d(&f[..w], &mut out[..w], &mut v, &mut z);
        g[row * w..(row + 1) * w].copy_from_slice(&out[..w]);
    }
    let res = grid.resolution_m();
    g.iter()
        .map(|&d2| {
            if d2 >= FAR * 0.5 {
                f32::INFINITY
            } else {
                (d2.sqrt() * res) as f32
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{FREE, OCCUPIED, Origin, UNKNOWN};

    #[test]
    fn matches_brute_force_on_random_grids() {
        let mut seed = 99u64;
        let mut rnd = move || {
            seed = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (seed >> 33) as u32
        };
        for trial in 0..40 {
            let (w, h) = (1 + rnd() as usize % 37, 1 + rnd() as usize % 29);
            let density = 1 + rnd() % 30;
            let cells: Vec<i8> = (0..w * h)
                .map(|_| match rnd() % 100 {
                    x if x < density => OCCUPIED,
                    x if x < density + 3 => UNKNOWN,
                    _ => FREE,
                })
                .collect();
            let grid = Grid::new(w, h, 0.05, Origin::default(), cells).unwrap();
            let fast = clearance_m(&grid);
            let blocked: Vec<(usize, usize)> = (0..w * h)
                .filter(|&i| !Grid::is_passable_value(grid.cells()[i]))
                .map(|i| (i % w, i / w))
                .collect();
            for (i, &got) in fast.iter().enumerate() {
                let (c, r) = (i % w, i / w);
                let brute = blocked
                    .iter()
                    .map(|&(bc, br)| {
                        ((bc as f64 - c as f64).powi(2) + (br as f64 - r as f64).powi(2)).sqrt()
                            * 0.05
                    })
                    .fold(f64::INFINITY, f64::min);
                if brute.is_infinite() {
                    assert!(got.is_infinite(), "trial {trial} cell {i}");
                } else {
                    assert!(
                        (got as f64 - brute).abs() < 1e-5,
                        "trial {trial} cell ({c}, {r}): {} vs {brute}",
                        got
                    );
                }
            }
        }
    }
}
