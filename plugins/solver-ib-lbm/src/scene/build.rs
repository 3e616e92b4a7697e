//! A checked scene to a flow: its lattice, edges and initial velocity, and its bodies.

use super::config::{
    CylinderBody, EdgeConfig, InitialFlow, Perturbation, SceneBody, SceneConfig, SwimmerBody,
};
use crate::cases::CaseError;
use crate::flow::{Body, Flow, Follow, Motion, Swimmer, cylinder};
use crate::lattice::refinement::coarse_tau;
use crate::lattice::{Edge, Edges};
use crate::solver::ObstacleMotion;
use crate::units::Units;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;
use std::f64::consts::TAU;
use wriggler_swimmer::{GaitParams, Kinematics};

/// What the lake needs to know of a body to make coefficients of its forces.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct SceneBodyInfo {
    /// Its id.
    pub id: String,
    /// `cylinder` or `swimmer`.
    pub kind: String,
    /// `fixed`, `towed`, `free` (cylinders) or `swimming`.
    pub motion: String,
    /// The length its coefficients are made with: a cylinder's diameter, a swimmer's body length (m).
    pub reference_length: f64,
    /// Its density (kg/m^3): a free cylinder's, a swimmer's body; held and towed cylinders the fluid's.
    pub density: f64,
}

/// A scene built: the flow at t = 0, its bodies, the swimmers' gaits (in body order), and the inlets at
/// full speed for the ramp (of the coarse lattice around a refined patch).
pub struct BuiltScene {
    /// The flow.
    pub flow: Flow,
    /// One entry per body, in the scene's order (the flow's body order).
    pub bodies: Vec<SceneBodyInfo>,
    /// The gait of each swimmer, in body order.
    pub gaits: Vec<GaitParams>,
    /// The edges at full inlet speed.
    pub edges: Edges,
    /// The longest inlet ramp (s); 0 for none.
    pub ramp: f64,
    /// Each edge's ramp (s), west, east, south, north; 0 where there is none.
    pub ramps: [f64; 4],
}

/// Builds `config` (checked first): the lattice with its edges and initial flow, then every body.
pub fn build_scene(config: &SceneConfig) -> Result<BuiltScene, CaseError> {
    config
        .check()
        .map_err(|e| CaseError::Invalid(format!("scene: {e}")))?;
    let (dx, dt) = (config.dx(), config.dt());
    let units = Units {
        dx,
        dt,
        density: config.fluid.density,
    };
    // The lattice that covers the domain, with its edges and initial flow: the whole domain at dx, or around
    // a refined patch at 2 dx (the same lattice speeds, acoustic scaling).
    let layout = config.patch_layout();
    let ([nx, ny], spacing) = match &layout {
        None => (config.nodes(), dx),
        Some(layout) => (layout.coarse_nodes, 2.0 * dx),
    };
    let to_lattice = config.velocity_scale() * dt / dx;
    let length = config.length_scale();
    // Node i sits at (i + 1/2) spacing, so halfway walls lie exactly at 0 and at the domain's size.
    let along = |k: usize| (k as f64 + 0.5) * spacing / length;
    let sizes = [nx as f64 * spacing / length, ny as f64 * spacing / length];
    let edge = |name: &str, e: &EdgeConfig| -> Edge {
        match e {
            EdgeConfig::Periodic => Edge::Periodic,
            EdgeConfig::Wall => Edge::Wall {
                velocity: [0.0, 0.0],
            },
            EdgeConfig::MovingWall { velocity } => Edge::Wall {
                velocity: [velocity[0] * to_lattice, velocity[1] * to_lattice],
            },
            EdgeConfig::FreeSlip => Edge::FreeSlip,
            EdgeConfig::Outlet => Edge::Outflow,
            EdgeConfig::Inlet(inlet) => {
                let (count, span, normal) = match name {
                    "west" => (ny, sizes[1], [1.0, 0.0]),
                    "east" => (ny, sizes[1], [-1.0, 0.0]),
                    "south" => (nx, sizes[0], [0.0, 1.0]),
                    _ => (nx, sizes[0], [0.0, -1.0]),
                };
                Edge::Inlet {
                    velocity: (0..count)
                        .map(|k| {
                            let u = inlet.profile.speed_at(along(k), span) * to_lattice;
                            [u * normal[0], u * normal[1]]
                        })
                        .collect(),
                }
            }
        }
    };
    let e = &config.domain.edges;
    let edges = Edges {
        west: edge("west", &e.west),
        east: edge("east", &e.east),
        south: edge("south", &e.south),
        north: edge("north", &e.north),
    };
    let ramps = e.named().map(|(_, edge)| match edge {
        EdgeConfig::Inlet(inlet) => inlet.ramp * config.time_scale(),
        _ => 0.0,
    });
    let ramp = ramps.iter().copied().fold(0.0, f64::max);
    let start_edges = if ramp > 0.0 {
        ramped(&edges, &ramps, 0.0)
    } else {
        edges.clone()
    };
    let tau = units.tau(config.viscosity());
    let domain_tau = match layout {
        None => tau,
        Some(_) => coarse_tau(tau),
    };
    let mut lattice = config.collision.lattice(nx, ny, start_edges, domain_tau)?;
    {
        let initial = initial_velocity(config, &edges, nx, ny, to_lattice);
        let perturbation = config
            .perturbation
            .as_ref()
            .map(|p| perturbation_field(p, nx, ny, config.reference_lattice_speed()));
        lattice.fill_equilibrium(|i, j| {
            let (mut u, mut v) = initial(i, j);
            if let Some(field) = &perturbation {
                let d = field[j * nx + i];
                u += d[0];
                v += d[1];
            }
            (1.0, u, v)
        });
    }
    let mut flow = match layout {
        None => Flow::new(lattice, units, [0.5 * dx, 0.5 * dx], config.ib.clone()),
        Some(layout) => Flow::refined(
            lattice,
            layout.origin,
            layout.nodes,
            config.collision.rates(tau),
            units,
            layout.first_node(dx),
            config.ib.clone(),
        )?,
    };
    flow.reference_speed = config.reference_lattice_speed();
    let mut bodies = Vec::new();
    let mut gaits = Vec::new();
    for (index, body) in config.bodies.iter().enumerate() {
        let id = body.id(index);
        match body {
            SceneBody::Cylinder(CylinderBody {
                centre,
                diameter,
                motion,
                ..
            }) => {
                let velocity = config.velocity_scale();
                let (motion, label) = match motion {
                    ObstacleMotion::Fixed => (Motion::Fixed, "fixed"),
                    ObstacleMotion::Towed { velocity: v } => (
                        Motion::Towed {
                            velocity: [v[0] * velocity, v[1] * velocity],
                        },
                        "towed",
                    ),
                    ObstacleMotion::Free { density } => {
                        (Motion::Free { density: *density }, "free")
                    }
                };
                let density = match motion {
                    Motion::Free { density } => density,
                    _ => config.fluid.density,
                };
                flow.add(Body::Cylinder(cylinder(
                    [centre[0] * length, centre[1] * length],
                    0.5 * diameter * length,
                    motion,
                    dx,
                    config.fluid.density,
                    config.ib.retraction,
                )));
                bodies.push(SceneBodyInfo {
                    id,
                    kind: "cylinder".into(),
                    motion: label.into(),
                    reference_length: diameter * length,
                    density,
                });
            }
            SceneBody::Swimmer(SwimmerBody {
                position,
                heading,
                body,
                gait,
                ..
            }) => {
                let kinematics = Kinematics::new(body)
                    .map_err(|e| CaseError::Invalid(format!("scene: bodies[{index}]: {e}")))?;
                let swimmer = Swimmer::new(
                    kinematics,
                    gait,
                    [position[0] * length, position[1] * length],
                    *heading,
                );
                flow.add(Body::Swimmer(swimmer));
                gaits.push(gait.clone());
                bodies.push(SceneBodyInfo {
                    id,
                    kind: "swimmer".into(),
                    motion: "swimming".into(),
                    reference_length: body.length,
                    density: body.density,
                });
            }
        }
    }
    if let Some(body) = config.followed_body() {
        let anchor = flow.to_lattice(&flow.bodies[body].state().state.position);
        flow.follow = Some(Follow::Patch { body, anchor });
    }
    let g = config.length_scale() / config.time_scale().powi(2);
    flow.set_gravity([config.fluid.gravity[0] * g, config.fluid.gravity[1] * g]);
    Ok(BuiltScene {
        flow,
        bodies,
        gaits,
        edges,
        ramp,
        ramps,
    })
}

/// The inlets of `edges` scaled by their ramps at time `t` (s): sin^2 from 0 to 1 over each ramp.
pub(super) fn ramped(edges: &Edges, ramps: &[f64; 4], t: f64) -> Edges {
    let scale = |edge: &Edge, ramp: f64| match edge {
        Edge::Inlet { velocity } if ramp > 0.0 => {
            let s = (0.5 * std::f64::consts::PI * (t / ramp).min(1.0))
                .sin()
                .powi(2);
            Edge::Inlet {
                velocity: velocity.iter().map(|u| [s * u[0], s * u[1]]).collect(),
            }
        }
        other => other.clone(),
    };
    Edges {
        west: scale(&edges.west, ramps[0]),
        east: scale(&edges.east, ramps[1]),
        south: scale(&edges.south, ramps[2]),
        north: scale(&edges.north, ramps[3]),
    }
}

/// The initial velocity at node (i, j), lattice units.
fn initial_velocity<'a>(
    config: &SceneConfig,
    edges: &'a Edges,
    nx: usize,
    ny: usize,
    to_lattice: f64,
) -> Box<dyn Fn(usize, usize) -> (f64, f64) + 'a> {
    match &config.initial {
        InitialFlow::Rest => Box::new(|_, _| (0.0, 0.0)),
        InitialFlow::Uniform { velocity } => {
            let (u, v) = (velocity[0] * to_lattice, velocity[1] * to_lattice);
            Box::new(move |_, _| (u, v))
        }
        InitialFlow::Inlet => {
            let profile = |edge: &'a Edge| match edge {
                Edge::Inlet { velocity } => Some(velocity),
                _ => None,
            };
            if let Some(v) = profile(&edges.west).or(profile(&edges.east)) {
                Box::new(move |_, j| (v[j.min(ny - 1)][0], v[j.min(ny - 1)][1]))
            } else if let Some(v) = profile(&edges.south).or(profile(&edges.north)) {
                Box::new(move |i, _| (v[i.min(nx - 1)][0], v[i.min(nx - 1)][1]))
            } else {
                Box::new(|_, _| (0.0, 0.0))
            }
        }
    }
}

/// A divergence-free velocity field (lattice units) from a random stream function of `modes` x `modes`
/// Fourier modes over the domain, scaled so its largest speed is `amplitude` x the reference speed.
fn perturbation_field(p: &Perturbation, nx: usize, ny: usize, reference: f64) -> Vec<[f64; 2]> {
    let mut rng = ChaCha8Rng::seed_from_u64(p.seed);
    let (lx, ly) = (nx as f64, ny as f64);
    let modes: Vec<(f64, f64, f64, f64, f64)> = (1..=p.modes)
        .flat_map(|m| (1..=p.modes).map(move |n| (m, n)))
        .map(|(m, n)| {
            let (kx, ky) = (TAU * f64::from(m) / lx, TAU * f64::from(n) / ly);
            // Weaker short waves: the disturbance lives at the large scales.
            let a = rng.gen_range(-1.0..1.0) / (kx * kx + ky * ky).sqrt();
            (a, kx, ky, rng.gen_range(0.0..TAU), rng.gen_range(0.0..TAU))
        })
        .collect();
    let mut field: Vec<[f64; 2]> = (0..ny)
        .flat_map(|j| (0..nx).map(move |i| (i, j)))
        .map(|(i, j)| {
            let (x, y) = (i as f64, j as f64);
            modes.iter().fold([0.0, 0.0], |acc, (a, kx, ky, px, py)| {
                // psi = a sin(kx x + px) sin(ky y + py); u = d psi / dy, v = -d psi / dx.
                let (sx, cx) = (kx * x + px).sin_cos();
                let (sy, cy) = (ky * y + py).sin_cos();
                [acc[0] + a * ky * sx * cy, acc[1] - a * kx * cx * sy]
            })
        })
        .collect();
    let peak = field.iter().map(|u| u[0].hypot(u[1])).fold(0.0, f64::max);
    if peak > 0.0 {
        let s = p.amplitude * reference / peak;
        for u in &mut field {
            u[0] *= s;
            u[1] *= s;
        }
    }
    field
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::Perturbation;

    /// The perturbation's largest speed is the one asked for, the same seed gives the same field and another
    /// seed another, and the field is divergence-free: the curl of a stream function, whose central-difference
    /// divergence is only the differences' own error, (k_y sin k_x - k_x sin k_y) / (k_x k_y) ~ k^2 / 6 of
    /// the vorticity for these wavelengths, under 5%.
    #[test]
    fn perturbation_is_seeded_sized_and_divergence_free() {
        let (nx, ny) = (60, 40);
        let p = Perturbation {
            amplitude: 0.02,
            seed: 3,
            modes: 4,
        };
        let field = perturbation_field(&p, nx, ny, 0.05);
        let peak = field.iter().map(|u| u[0].hypot(u[1])).fold(0.0, f64::max);
        assert!((peak - 0.001).abs() < 1e-15, "{peak}");
        assert_eq!(field, perturbation_field(&p, nx, ny, 0.05));
        assert_ne!(
            field,
            perturbation_field(
                &Perturbation {
                    seed: 4,
                    ..p.clone()
                },
                nx,
                ny,
                0.05
            )
        );
        let at = |i: usize, j: usize| field[j * nx + i];
        let (mut divergence, mut vorticity) = (0.0f64, 0.0f64);
        for j in 1..ny - 1 {
            for i in 1..nx - 1 {
                let dudx = 0.5 * (at(i + 1, j)[0] - at(i - 1, j)[0]);
                let dvdy = 0.5 * (at(i, j + 1)[1] - at(i, j - 1)[1]);
                let dvdx = 0.5 * (at(i + 1, j)[1] - at(i - 1, j)[1]);
                let dudy = 0.5 * (at(i, j + 1)[0] - at(i, j - 1)[0]);
                divergence = divergence.max((dudx + dvdy).abs());
                vorticity = vorticity.max((dvdx - dudy).abs());
            }
        }
        assert!(divergence < 0.05 * vorticity, "{divergence} vs {vorticity}");
    }

    #[test]
    fn a_ramped_inlet_rises_from_rest_as_sin_squared() {
        let edges = Edges {
            west: Edge::Inlet {
                velocity: vec![[0.04, 0.0]; 3],
            },
            east: Edge::Outflow,
            south: Edge::Wall {
                velocity: [0.0, 0.0],
            },
            north: Edge::Wall {
                velocity: [0.0, 0.0],
            },
        };
        let ramps = [2.0, 0.0, 0.0, 0.0];
        let speed = |t: f64| match ramped(&edges, &ramps, t).west {
            Edge::Inlet { velocity } => velocity[1][0],
            _ => unreachable!(),
        };
        assert_eq!(speed(0.0), 0.0);
        assert!((speed(1.0) - 0.02).abs() < 1e-15);
        assert!((speed(0.5) - 0.04 * (std::f64::consts::PI / 8.0).sin().powi(2)).abs() < 1e-15);
        assert_eq!(speed(2.0), 0.04);
        assert_eq!(speed(5.0), 0.04);
        assert_eq!(ramped(&edges, &ramps, 0.3).south, edges.south);
    }
}
