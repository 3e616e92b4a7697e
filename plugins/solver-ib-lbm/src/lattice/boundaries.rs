//! What lies beyond the domain's edges (periodic, wall, free-slip wall, inlet, outflow) and the general pull
//! of a node's populations with those edge rules.

use super::stencil::{C, OPPOSITE, Q, W, equilibrium_q, raw_moments};
use super::storage::Stored;

/// The direction mirrored in a horizontal wall (c_y -> -c_y) and in a vertical one (c_x -> -c_x).
const MIRROR_Y: [usize; Q] = [0, 1, 4, 3, 2, 8, 7, 6, 5];
const MIRROR_X: [usize; Q] = [0, 3, 2, 1, 4, 6, 5, 8, 7];

/// What lies beyond one edge of the domain.
#[derive(Clone, Debug, PartialEq)]
pub enum Edge {
    /// The opposite edge (must be periodic too).
    Periodic,
    /// No-slip wall halfway between the edge nodes and the ghost nodes, moving tangentially at `velocity`
    /// (halfway bounce-back with the moving-wall correction).
    Wall {
        /// Wall velocity (lattice units).
        velocity: [f64; 2],
    },
    /// Free-slip (symmetry) wall halfway between the edge nodes and the ghost nodes: no flow through it and no
    /// shear on it, by specular reflection (a population leaving towards the wall comes back mirrored in the
    /// wall's normal, one node further along it). An "unbounded" flow can use it for its sides instead of
    /// periodic ones. In a corner against a non-periodic side a diagonal population comes back as from
    /// bounce-back.
    FreeSlip,
    /// Prescribed velocity, per edge node, imposed halfway outside by velocity bounce-back (Ladd).
    Inlet {
        /// Velocity at each node along the edge (lattice units), in edge order (x for south/north, y for
        /// west/east).
        velocity: Vec<[f64; 2]>,
    },
    /// Open edge at reference density 1: the ghost populations are the equilibrium at density 1 and the
    /// edge node's velocity plus the edge node's non-equilibrium part (Guo's non-equilibrium extrapolation).
    Outflow,
}

/// The four edges of the domain.
#[derive(Clone, Debug, PartialEq)]
pub struct Edges {
    /// x = 0 side.
    pub west: Edge,
    /// x = nx - 1 side.
    pub east: Edge,
    /// y = 0 side.
    pub south: Edge,
    /// y = ny - 1 side.
    pub north: Edge,
}

impl Edges {
    /// Periodic edges come in opposite pairs and every inlet gives one velocity per edge node of an `nx` x
    /// `ny` domain.
    pub fn check(&self, nx: usize, ny: usize) -> Result<(), super::LatticeError> {
        use super::LatticeError;
        if (self.west == Edge::Periodic) != (self.east == Edge::Periodic) {
            return Err(LatticeError::UnpairedPeriodic { axis: "west/east" });
        }
        if (self.south == Edge::Periodic) != (self.north == Edge::Periodic) {
            return Err(LatticeError::UnpairedPeriodic {
                axis: "south/north",
            });
        }
        for (name, edge, expected) in [
            ("west", &self.west, ny),
            ("east", &self.east, ny),
            ("south", &self.south, nx),
            ("north", &self.north, nx),
        ] {
            if let Edge::Inlet { velocity } = edge
                && velocity.len() != expected
            {
                return Err(LatticeError::InletLength {
                    edge: name,
                    got: velocity.len(),
                    expected,
                });
            }
        }
        Ok(())
    }

    /// Fully periodic.
    pub fn periodic() -> Self {
        Self::all(Edge::Periodic)
    }

    /// The same edge on all four sides.
    pub fn all(edge: Edge) -> Self {
        Self {
            west: edge.clone(),
            east: edge.clone(),
            south: edge.clone(),
            north: edge,
        }
    }

    pub(super) fn y_periodic(&self) -> bool {
        self.south == Edge::Periodic
    }
}

/// The density and velocity of every node along each outflow edge, from which the ghosts beyond it are built:
/// an edge node's are shared by the ghosts of up to three of its neighbours, so a step computes them once
/// rather than once per ghost population.
#[derive(Clone, Debug, Default)]
pub(super) struct OutflowMoments {
    /// Per side (west, east, south, north), per node along it: (rho, ux, uy); empty unless an outflow.
    sides: [Vec<[f64; 3]>; 4],
}

/// The four sides, in [`OutflowMoments`]'s order.
#[derive(Clone, Copy, Debug)]
enum Side {
    West,
    East,
    South,
    North,
}

/// The density and velocity of populations `f`, as the outflow rule takes them.
#[inline(always)]
fn outflow_moments(f: &[f64; Q]) -> [f64; 3] {
    let (rho, jx, jy) = raw_moments(f);
    [rho, jx / rho, jy / rho]
}

impl OutflowMoments {
    /// The moments of the outflow edges' nodes of `src`.
    pub(super) fn of<P: Stored>(src: &[P], nx: usize, ny: usize, edges: &Edges) -> Self {
        let at = |x: usize, y: usize| -> [f64; 3] {
            outflow_moments(&std::array::from_fn(|q| {
                src[(y * Q + q) * nx + x].load(W[q])
            }))
        };
        let side = |edge: &Edge, nodes: usize, node: &dyn Fn(usize) -> [f64; 3]| {
            if *edge == Edge::Outflow {
                (0..nodes).map(node).collect()
            } else {
                Vec::new()
            }
        };
        Self {
            sides: [
                side(&edges.west, ny, &|y| at(0, y)),
                side(&edges.east, ny, &|y| at(nx - 1, y)),
                side(&edges.south, nx, &|x| at(x, 0)),
                side(&edges.north, nx, &|x| at(x, ny - 1)),
            ],
        }
    }

    /// The moments of edge node (x, y) of `side`, if computed.
    #[inline]
    fn at(&self, side: Side, x: usize, y: usize) -> Option<[f64; 3]> {
        let along = match side {
            Side::West | Side::East => y,
            Side::South | Side::North => x,
        };
        self.sides[side as usize].get(along).copied()
    }
}

/// The general pull of all nine populations into node (x, y), with the edge rules. A source beyond a
/// south/north edge is resolved by that edge first, so corners follow the south/north rule. `outflow` holds
/// the moments of the outflow edges' nodes of `src` (computed here, node by node, where it does not).
pub(super) fn gather<P: Stored>(
    src: &[P],
    nx: usize,
    ny: usize,
    edges: &Edges,
    outflow: &OutflowMoments,
    x: usize,
    y: usize,
) -> [f64; Q] {
    let at = |x: usize, y: usize, q: usize| src[(y * Q + q) * nx + x].load(W[q]);
    if x > 0 && y > 0 && x + 1 < nx && y + 1 < ny {
        // Every upstream neighbour is inside the domain.
        return std::array::from_fn(|q| {
            let sx = (x as i64 - i64::from(C[q][0])) as usize;
            let sy = (y as i64 - i64::from(C[q][1])) as usize;
            at(sx, sy, q)
        });
    }
    std::array::from_fn(|q| {
        let sx = x as i64 - i64::from(C[q][0]);
        let sy = y as i64 - i64::from(C[q][1]);
        let (nxi, nyi) = (nx as i64, ny as i64);
        // Which edge, if any, the source lies beyond, and the coordinate along that edge.
        let beyond_south_north = if sy < 0 {
            Some((Side::South, &edges.south, x))
        } else if sy >= nyi {
            Some((Side::North, &edges.north, x))
        } else {
            None
        };
        let mut across_y = true;
        let beyond = match beyond_south_north {
            Some((_, Edge::Periodic, _)) | None => {
                across_y = false;
                if sx < 0 {
                    Some((Side::West, &edges.west, y))
                } else if sx >= nxi {
                    Some((Side::East, &edges.east, y))
                } else {
                    None
                }
            }
            other => other,
        };
        // A source is at most one node outside, so wrapping needs no division.
        let wrap = |s: i64, n: i64| {
            if s < 0 {
                (s + n) as usize
            } else if s >= n {
                (s - n) as usize
            } else {
                s as usize
            }
        };
        match beyond {
            Some((_, Edge::FreeSlip, _)) => {
                // The source along the wall is inside the domain or across a periodic side (wrapped).
                let along_inside = (0..nxi).contains(&sx) || edges.west == Edge::Periodic;
                if across_y && along_inside {
                    // Left (x - c_x, y) towards the wall mirrored in y, arrives here.
                    at(wrap(sx, nxi), y, MIRROR_Y[q])
                } else if across_y {
                    // A corner against a non-periodic side too: back from both walls, as bounce-back.
                    at(x, y, OPPOSITE[q])
                } else {
                    // Across a west/east wall the source's y is inside or across a periodic side.
                    at(x, wrap(sy, nyi), MIRROR_X[q])
                }
            }
            None | Some((_, Edge::Periodic, _)) => at(wrap(sx, nxi), wrap(sy, nyi), q),
            Some((_, Edge::Wall { velocity }, _)) => {
                let cu = f64::from(C[q][0]) * velocity[0] + f64::from(C[q][1]) * velocity[1];
                at(x, y, OPPOSITE[q]) + 6.0 * W[q] * cu
            }
            Some((_, Edge::Inlet { velocity }, along)) => {
                let u = velocity[along];
                let cu = f64::from(C[q][0]) * u[0] + f64::from(C[q][1]) * u[1];
                at(x, y, OPPOSITE[q]) + 6.0 * W[q] * cu
            }
            Some((side, Edge::Outflow, _)) => {
                // Ghost = equilibrium at density 1 with the neighbour's velocity + its non-equilibrium part.
                let bx = sx.clamp(0, nxi - 1) as usize;
                let by = sy.clamp(0, nyi - 1) as usize;
                let [rho, ux, uy] = outflow
                    .at(side, bx, by)
                    .unwrap_or_else(|| outflow_moments(&std::array::from_fn(|k| at(bx, by, k))));
                equilibrium_q(q, 1.0, ux, uy) + at(bx, by, q) - equilibrium_q(q, rho, ux, uy)
            }
        }
    })
}
