//! Loads on a body in its own frame: the rotation from the world into a body's frame, the net force and
//! torque of point forces, the rigid-mode completion of surface forces (what the CFD's dataset, the clone and
//! the surrogate share), and the one small linear solve they need (also the CFD's implicit rigid-body
//! coupling).

/// Turns a vector by `-angle` (given its cosine and sine): a world vector into the frame of a body heading at
/// `angle`.
pub fn unrotate(v: [f64; 2], cos: f64, sin: f64) -> [f64; 2] {
    [cos * v[0] + sin * v[1], -sin * v[0] + cos * v[1]]
}

/// Net force and torque about `centre` of `forces` applied at `points`: `[fx, fy, torque]`.
pub fn net_load(points: &[[f64; 2]], forces: &[[f64; 2]], centre: [f64; 2]) -> [f64; 3] {
    let mut s = [0.0; 3];
    for (p, f) in points.iter().zip(forces) {
        s[0] += f[0];
        s[1] += f[1];
        s[2] += (p[0] - centre[0]) * f[1] - (p[1] - centre[1]) * f[0];
    }
    s
}

/// Per-point forces that add up to a given net force and torque: `forces` on the `outline` points (relative to
/// the centre of mass) plus the smallest correction (in the sum of squares) that makes them sum to `net` and
/// `torque`. The correction is a rigid-mode field a + w x r: in a body with fluid inside (the IB-LBM), the
/// fluid enclosed by the outline moves with the body and takes part of the load that the outline markers alone
/// do not show, and a clone that moves the body with the sum of its per-point forces must see the load that
/// really moved it. Returns the forces and the size of the correction's net force.
pub fn rigid_mode_completion(
    outline: &[[f64; 2]],
    forces: &[[f64; 2]],
    net: [f64; 2],
    torque: f64,
) -> (Vec<[f64; 2]>, f64) {
    let n = outline.len() as f64;
    let [fx, fy, t] = net_load(outline, forces, [0.0, 0.0]);
    let (mut rx, mut ry, mut r2) = (0.0, 0.0, 0.0);
    for r in outline {
        rx += r[0];
        ry += r[1];
        r2 += r[0] * r[0] + r[1] * r[1];
    }
    let (dfx, dfy, dt) = (net[0] - fx, net[1] - fy, torque - t);
    // c_i = a + w (-r_y, r_x): sum c = n a + w (-Ry, Rx); sum r x c = R x a + w sum r^2.
    let m = [[n, 0.0, -ry], [0.0, n, rx], [-ry, rx, r2]];
    let [ax, ay, w] = solve3(m, [dfx, dfy, dt]).unwrap_or([dfx / n, dfy / n, 0.0]);
    let out = outline
        .iter()
        .zip(forces)
        .map(|(r, f)| [f[0] + ax - w * r[1], f[1] + ay + w * r[0]])
        .collect();
    (out, dfx.hypot(dfy))
}

/// Solves the 3 x 3 system a x = b by Gaussian elimination with partial pivoting; None if it is singular or
/// the answer is not finite.
#[allow(clippy::needless_range_loop)] // row and column indices are the algorithm
pub fn solve3(mut a: [[f64; 3]; 3], mut b: [f64; 3]) -> Option<[f64; 3]> {
    for col in 0..3 {
        let pivot = (col..3).max_by(|&i, &j| a[i][col].abs().total_cmp(&a[j][col].abs()))?;
        if a[pivot][col] == 0.0 || !a[pivot][col].is_finite() {
            return None;
        }
        a.swap(col, pivot);
        b.swap(col, pivot);
        for row in col + 1..3 {
            let factor = a[row][col] / a[col][col];
            for k in col..3 {
                a[row][k] -= factor * a[col][k];
            }
            b[row] -= factor * b[col];
        }
    }
    let mut x = [0.0; 3];
    for row in (0..3).rev() {
        let tail: f64 = (row + 1..3).map(|k| a[row][k] * x[k]).sum();
        x[row] = (b[row] - tail) / a[row][row];
    }
    x.iter().all(|v| v.is_finite()).then_some(x)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn solve3_inverts_a_system_that_needs_pivoting_and_refuses_a_singular_one() {
        // A zero in the first pivot position: elimination without pivoting divides by it.
        let a = [[0.0, 2.0, 1.0], [1.0, 1.0, 0.0], [3.0, 0.0, 4.0]];
        let x = [0.5, -1.25, 2.0];
        let b: [f64; 3] = std::array::from_fn(|r| (0..3).map(|c| a[r][c] * x[c]).sum());
        let got = solve3(a, b).unwrap();
        for k in 0..3 {
            assert!((got[k] - x[k]).abs() < 1e-14, "{got:?}");
        }
        assert_eq!(
            solve3([[1.0, 2.0, 3.0], [2.0, 4.0, 6.0], [0.0, 1.0, 1.0]], b),
            None
        );
    }

    #[test]
    fn the_completion_reaches_the_net_load_with_the_smallest_rigid_correction() {
        let outline = [[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0], [0.0, -1.0], [0.5, 0.5]];
        let forces = [[0.1, 0.0], [0.0, 0.2], [-0.1, 0.3], [0.0, 0.0], [0.2, -0.1]];
        let (net, torque) = ([0.25, -0.5], 0.125);
        let (done, correction) = rigid_mode_completion(&outline, &forces, net, torque);
        let [fx, fy, t] = net_load(&outline, &done, [0.0, 0.0]);
        assert!((fx - net[0]).abs() < 1e-14 && (fy - net[1]).abs() < 1e-14);
        assert!((t - torque).abs() < 1e-14);
        let [gx, gy, _] = net_load(&outline, &forces, [0.0, 0.0]);
        assert!((correction - (net[0] - gx).hypot(net[1] - gy)).abs() < 1e-14);
        // Already balanced forces are left as they are.
        let [bx, by, bt] = net_load(&outline, &forces, [0.0, 0.0]);
        let (same, zero) = rigid_mode_completion(&outline, &forces, [bx, by], bt);
        assert!(zero < 1e-15);
        for (a, b) in same.iter().zip(&forces) {
            assert!((a[0] - b[0]).abs() < 1e-15 && (a[1] - b[1]).abs() < 1e-15);
        }
    }

    #[test]
    fn unrotate_undoes_a_turn_by_the_heading() {
        let heading: f64 = 0.7;
        let (sin, cos) = heading.sin_cos();
        let v = [0.3, -0.8];
        let world = [cos * v[0] - sin * v[1], sin * v[0] + cos * v[1]];
        let back = unrotate(world, cos, sin);
        assert!((back[0] - v[0]).abs() < 1e-15 && (back[1] - v[1]).abs() < 1e-15);
    }
}
