//! The fused stream-collide kernels: the branch-free interior row and its instruction-set dispatch.

use super::collision::{Rates, collide};
use super::stencil::{C, Q, W, raw_moments};
use super::storage::Stored;
use super::{ForceField, RowSources};

#[inline(always)]
pub(super) fn force_at(force: &ForceField, body: [f64; 2], x: usize, y: usize) -> (f64, f64) {
    let (fx, fy) = force.at(x, y);
    (fx + body[0], fy + body[1])
}

#[inline(always)]
pub(super) fn store<P: Stored>(out: &mut [P], nx: usize, x: usize, f: [f64; Q]) {
    for (q, v) in f.into_iter().enumerate() {
        out[q * nx + x] = P::keep(v, W[q]);
    }
}

/// Instruction-set dispatch of the interior loop. The loops are plain Rust; compiling a copy with AVX2+FMA or
/// AVX-512 enabled lets LLVM vectorise them 4 or 8 doubles wide instead of the 2 of the x86-64 baseline.
/// With AVX-512's 32 vector registers the fused loop ([`interior_row`]) keeps a node's nine populations and
/// its moments in registers; with the 16 of AVX2 and the baseline it spills them to the stack on every node,
/// which halved its speed, so those run the loop split by direction pairs ([`interior_row_by_pairs`]).
/// Results are bit-identical across the copies and the two loops: both evaluate the collision's formulas in
/// the same order, and Rust never contracts a * b + c into an FMA on its own. Every loop is generic over the
/// stored format ([`Stored`]); f64 loads and stores are the identity.
pub(super) mod simd {
    use super::{Q, Rates, RowMoments, Stored};

    /// The instruction set the interior loop is compiled for.
    #[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
    #[serde(rename_all = "lowercase")]
    pub enum Isa {
        /// The x86-64 baseline (SSE2) or the target's default.
        Baseline,
        /// AVX2 with FMA (x86-64).
        Avx2,
        /// AVX-512F (x86-64).
        Avx512,
    }

    /// How the interior of a row is looped over.
    #[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
    #[serde(rename_all = "lowercase")]
    pub enum RowLoop {
        /// One pass, every node's nine populations collided at once (needs 32 vector registers to stay out of
        /// the stack).
        Fused,
        /// Moments first, then the rest population and one pass per direction pair (few live values).
        Pairs,
    }

    /// Which compiled interior loop a lattice runs.
    #[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
    pub struct KernelChoice {
        /// The instruction set.
        pub isa: Isa,
        /// The loop.
        pub row_loop: RowLoop,
    }

    impl Isa {
        /// Every instruction set, narrowest first.
        pub const ALL: [Isa; 3] = [Isa::Baseline, Isa::Avx2, Isa::Avx512];

        /// Whether this CPU runs it.
        pub fn available(self) -> bool {
            match self {
                Isa::Baseline => true,
                #[cfg(target_arch = "x86_64")]
                Isa::Avx2 => {
                    std::arch::is_x86_feature_detected!("avx2")
                        && std::arch::is_x86_feature_detected!("fma")
                }
                #[cfg(target_arch = "x86_64")]
                Isa::Avx512 => std::arch::is_x86_feature_detected!("avx512f"),
                #[cfg(not(target_arch = "x86_64"))]
                _ => false,
            }
        }

        /// The widest one this CPU has.
        pub fn detect() -> Self {
            *Isa::ALL
                .iter()
                .rev()
                .find(|isa| isa.available())
                .unwrap_or(&Isa::Baseline)
        }

        /// Its name as the benchmark takes it.
        pub fn name(self) -> &'static str {
            match self {
                Isa::Baseline => "baseline",
                Isa::Avx2 => "avx2",
                Isa::Avx512 => "avx512",
            }
        }
    }

    impl RowLoop {
        /// Its name as the benchmark takes it.
        pub fn name(self) -> &'static str {
            match self {
                RowLoop::Fused => "fused",
                RowLoop::Pairs => "pairs",
            }
        }
    }

    impl KernelChoice {
        /// The fastest on this CPU as measured: the fused loop with AVX-512 (0.90-0.94 of the bound), the
        /// pair loop otherwise (the fused one spills to the stack with 16 vector registers).
        pub fn detect() -> Self {
            let isa = Isa::detect();
            let row_loop = if isa == Isa::Avx512 {
                RowLoop::Fused
            } else {
                RowLoop::Pairs
            };
            Self { isa, row_loop }
        }
    }

    macro_rules! compiled_for {
        ($name:ident, $features:literal) => {
            #[cfg(target_arch = "x86_64")]
            #[target_feature(enable = $features)]
            #[allow(clippy::too_many_arguments)]
            fn $name<const FORCED: bool, const PAIRS: bool, P: Stored>(
                scratch: &mut RowMoments,
                src: [&[P]; Q],
                out: [&mut [P]; Q],
                n: usize,
                rates: Rates,
                body_force: [f64; 2],
                force_x: &[f64],
                force_y: &[f64],
            ) {
                portable::<FORCED, PAIRS, P>(
                    scratch, src, out, n, rates, body_force, force_x, force_y,
                );
            }
        };
    }
    compiled_for!(row_avx2, "avx2,fma");
    compiled_for!(row_avx512, "avx512f");

    macro_rules! compiled_in_place_for {
        ($name:ident, $features:literal) => {
            #[cfg(target_arch = "x86_64")]
            #[target_feature(enable = $features)]
            fn $name<const PAIRS: bool>(
                scratch: &mut RowMoments,
                lanes: [&mut [f64]; Q],
                n: usize,
                rates: Rates,
                body_force: [f64; 2],
            ) {
                portable_in_place::<PAIRS>(scratch, lanes, n, rates, body_force);
            }
        };
    }
    compiled_in_place_for!(in_place_avx2, "avx2,fma");
    compiled_in_place_for!(in_place_avx512, "avx512f");

    #[inline(always)]
    fn portable_in_place<const PAIRS: bool>(
        scratch: &mut RowMoments,
        lanes: [&mut [f64]; Q],
        n: usize,
        rates: Rates,
        body_force: [f64; 2],
    ) {
        if PAIRS {
            super::collide_lanes_in_place_by_pairs(scratch, lanes, n, rates, body_force);
        } else {
            super::collide_lanes_in_place(lanes, n, rates, body_force);
        }
    }

    /// Collides `n` nodes in the nine `lanes` in place, each node's post-collision population of direction q
    /// stored in lane `OPPOSITE[q]` (the AA pattern's swap), with the loop `kernel` names (its instruction set
    /// must be available) and a uniform `body_force`.
    #[inline(always)]
    pub(crate) fn collide_row_in_place(
        kernel: KernelChoice,
        scratch: &mut RowMoments,
        lanes: [&mut [f64]; Q],
        n: usize,
        rates: Rates,
        body_force: [f64; 2],
    ) {
        let pairs = kernel.row_loop == RowLoop::Pairs;
        match kernel.isa {
            // SAFETY (both arms): a kernel choice holds AVX2 or AVX-512 only after `Isa::available` reported the
            // features the functions are compiled for.
            #[cfg(target_arch = "x86_64")]
            #[allow(unsafe_code)]
            Isa::Avx2 => unsafe {
                if pairs {
                    in_place_avx2::<true>(scratch, lanes, n, rates, body_force)
                } else {
                    in_place_avx2::<false>(scratch, lanes, n, rates, body_force)
                }
            },
            #[cfg(target_arch = "x86_64")]
            #[allow(unsafe_code)]
            Isa::Avx512 => unsafe {
                if pairs {
                    in_place_avx512::<true>(scratch, lanes, n, rates, body_force)
                } else {
                    in_place_avx512::<false>(scratch, lanes, n, rates, body_force)
                }
            },
            _ if pairs => portable_in_place::<true>(scratch, lanes, n, rates, body_force),
            _ => portable_in_place::<false>(scratch, lanes, n, rates, body_force),
        }
    }

    #[allow(clippy::too_many_arguments)]
    #[inline(always)]
    fn portable<const FORCED: bool, const PAIRS: bool, P: Stored>(
        scratch: &mut RowMoments,
        src: [&[P]; Q],
        out: [&mut [P]; Q],
        n: usize,
        rates: Rates,
        body_force: [f64; 2],
        force_x: &[f64],
        force_y: &[f64],
    ) {
        if PAIRS {
            super::collide_lanes_by_pairs::<FORCED, P>(
                scratch, src, out, n, rates, body_force, force_x, force_y,
            );
        } else {
            super::collide_lanes::<FORCED, P>(src, out, n, rates, body_force, force_x, force_y);
        }
    }

    /// Collides `n` nodes whose populations lie in the nine lanes `src` (lane q holds direction q, one node
    /// per element) into the nine lanes `out`, with the loop `kernel` names; its instruction set must be
    /// available (see [`crate::lattice::Lattice::set_kernel`]). `force_x` / `force_y` (length `n`, read when
    /// `FORCED`) add to the uniform `body_force`.
    #[allow(clippy::too_many_arguments)]
    #[inline(always)]
    pub(crate) fn collide_row<const FORCED: bool, P: Stored>(
        kernel: KernelChoice,
        scratch: &mut RowMoments,
        src: [&[P]; Q],
        out: [&mut [P]; Q],
        n: usize,
        rates: Rates,
        body_force: [f64; 2],
        force_x: &[f64],
        force_y: &[f64],
    ) {
        match (kernel.isa, kernel.row_loop) {
            // SAFETY (every arm below): a lattice holds an AVX2 or AVX-512 choice only after `Isa::available`
            // reported the features the functions are compiled for.
            #[cfg(target_arch = "x86_64")]
            #[allow(unsafe_code)]
            (Isa::Avx2, RowLoop::Pairs) => unsafe {
                row_avx2::<FORCED, true, P>(
                    scratch, src, out, n, rates, body_force, force_x, force_y,
                )
            },
            #[cfg(target_arch = "x86_64")]
            #[allow(unsafe_code)]
            (Isa::Avx2, RowLoop::Fused) => unsafe {
                row_avx2::<FORCED, false, P>(
                    scratch, src, out, n, rates, body_force, force_x, force_y,
                )
            },
            #[cfg(target_arch = "x86_64")]
            #[allow(unsafe_code)]
            (Isa::Avx512, RowLoop::Pairs) => unsafe {
                row_avx512::<FORCED, true, P>(
                    scratch, src, out, n, rates, body_force, force_x, force_y,
                )
            },
            #[cfg(target_arch = "x86_64")]
            #[allow(unsafe_code)]
            (Isa::Avx512, RowLoop::Fused) => unsafe {
                row_avx512::<FORCED, false, P>(
                    scratch, src, out, n, rates, body_force, force_x, force_y,
                )
            },
            (_, RowLoop::Pairs) => portable::<FORCED, true, P>(
                scratch, src, out, n, rates, body_force, force_x, force_y,
            ),
            (_, RowLoop::Fused) => portable::<FORCED, false, P>(
                scratch, src, out, n, rates, body_force, force_x, force_y,
            ),
        }
    }
}

/// The moments and force density of every interior node of one row, for [`interior_row_by_pairs`]; one per
/// worker, reused across its rows.
#[derive(Default)]
pub(super) struct RowMoments {
    rho: Vec<f64>,
    ux: Vec<f64>,
    uy: Vec<f64>,
    usq: Vec<f64>,
    uf: Vec<f64>,
    fx: Vec<f64>,
    fy: Vec<f64>,
}

/// The same output row as [`interior_row`] in two passes with few live values each: first every node's
/// moments and force, then the rest population and each pair (q, opposite q) over the whole row, which reads
/// the pair's two source lanes and the moments and writes the pair's two output lanes. The collision is
/// [`collide`]'s, formula for formula.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn collide_lanes_by_pairs<const FORCED: bool, P: Stored>(
    m: &mut RowMoments,
    s: [&[P]; Q],
    mut o: [&mut [P]; Q],
    n: usize,
    rates: Rates,
    body_force: [f64; 2],
    force_x: &[f64],
    force_y: &[f64],
) {
    row_moments::<FORCED, P>(m, s, n, body_force, force_x, force_y);
    let m = &*m;
    let (wp, wm) = (rates.plus, rates.minus);
    let (ap, am) = (1.0 - 0.5 * wp, 1.0 - 0.5 * wm);
    let (f0, o0) = (&s[0][..n], &mut o[0][..n]);
    let (rho, usq, uf) = (&m.rho[..n], &m.usq[..n], &m.uf[..n]);
    for i in 0..n {
        o0[i] = P::keep(
            rest_update(f0[i].load(W[0]), rho[i], usq[i], uf[i], wp, ap),
            W[0],
        );
    }
    let [_, o1, o2, o3, o4, o5, o6, o7, o8] = &mut o;
    let rates = (wp, wm, ap, am);
    pair_pass::<0, P>(m, n, (s[1], s[3]), (o1, o3), W[1], rates);
    pair_pass::<1, P>(m, n, (s[2], s[4]), (o2, o4), W[2], rates);
    pair_pass::<2, P>(m, n, (s[5], s[7]), (o5, o7), W[5], rates);
    pair_pass::<3, P>(m, n, (s[6], s[8]), (o6, o8), W[6], rates);
}

/// One direction pair over a row: `PAIR` 0..3 is (E, W), (N, S), (NE, SW), (NW, SE), whose c . u and c . F
/// are ux, uy, ux + uy, uy - ux (and the same of F), as in [`collide`].
#[inline(always)]
fn pair_pass<const PAIR: usize, P: Stored>(
    m: &RowMoments,
    n: usize,
    (fq, fo): (&[P], &[P]),
    (oq, oo): (&mut &mut [P], &mut &mut [P]),
    w: f64,
    (wp, wm, ap, am): (f64, f64, f64, f64),
) {
    let (fq, fo, oq, oo) = (&fq[..n], &fo[..n], &mut oq[..n], &mut oo[..n]);
    let (rho, ux, uy, usq, uf) = (&m.rho[..n], &m.ux[..n], &m.uy[..n], &m.usq[..n], &m.uf[..n]);
    let (fxs, fys) = (&m.fx[..n], &m.fy[..n]);
    for i in 0..n {
        let (cu, cf) = pair_projections::<PAIR>(ux[i], uy[i], fxs[i], fys[i]);
        let (q, o) = pair_update(
            fq[i].load(w),
            fo[i].load(w),
            rho[i],
            usq[i],
            uf[i],
            cu,
            cf,
            w,
            (wp, wm, ap, am),
        );
        (oq[i], oo[i]) = (P::keep(q, w), P::keep(o, w));
    }
}

/// c . u and c . F of direction pair `PAIR` (see [`pair_pass`]).
#[inline(always)]
fn pair_projections<const PAIR: usize>(ux: f64, uy: f64, fx: f64, fy: f64) -> (f64, f64) {
    match PAIR {
        0 => (ux, fx),
        1 => (uy, fy),
        2 => (ux + uy, fx + fy),
        _ => (uy - ux, fy - fx),
    }
}

/// The collision of one direction pair (q, opposite q) at one node, as in [`collide`]: the post-collision
/// populations of q and of its opposite.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn pair_update(
    fq: f64,
    fo: f64,
    rho: f64,
    usq: f64,
    uf: f64,
    cu: f64,
    cf: f64,
    w: f64,
    (wp, wm, ap, am): (f64, f64, f64, f64),
) -> (f64, f64) {
    let eq_sym = w * rho * (1.0 + 4.5 * cu * cu - usq);
    let eq_anti = w * rho * 3.0 * cu;
    let sym = 0.5 * (fq + fo);
    let anti = 0.5 * (fq - fo);
    let sym_new = sym - wp * (sym - eq_sym) + ap * w * (9.0 * cu * cf - 3.0 * uf);
    let anti_new = anti - wm * (anti - eq_anti) + am * w * 3.0 * cf;
    (sym_new + anti_new, sym_new - anti_new)
}

/// The collision of the rest population at one node, as in [`collide`].
#[inline(always)]
fn rest_update(f0: f64, rho: f64, usq: f64, uf: f64, wp: f64, ap: f64) -> f64 {
    let eq0 = W[0] * rho * (1.0 - usq);
    f0 - wp * (f0 - eq0) - ap * W[0] * 3.0 * uf
}

/// Every node's moments and force density of `n` nodes in the lanes `s`, for the pair loops.
#[inline(always)]
fn row_moments<const FORCED: bool, P: Stored>(
    m: &mut RowMoments,
    s: [&[P]; Q],
    n: usize,
    body_force: [f64; 2],
    force_x: &[f64],
    force_y: &[f64],
) {
    for v in [
        &mut m.rho, &mut m.ux, &mut m.uy, &mut m.usq, &mut m.uf, &mut m.fx, &mut m.fy,
    ] {
        v.resize(n, 0.0);
    }
    {
        let (rho, ux, uy) = (&mut m.rho[..n], &mut m.ux[..n], &mut m.uy[..n]);
        let (usq, uf) = (&mut m.usq[..n], &mut m.uf[..n]);
        let (fxs, fys) = (&mut m.fx[..n], &mut m.fy[..n]);
        let (gx, gy) = if FORCED {
            (&force_x[..n], &force_y[..n])
        } else {
            (&[][..], &[][..])
        };
        for i in 0..n {
            let f: [f64; Q] = std::array::from_fn(|q| s[q][i].load(W[q]));
            let (fx, fy) = if FORCED {
                (gx[i] + body_force[0], gy[i] + body_force[1])
            } else {
                (body_force[0], body_force[1])
            };
            let (r, jx, jy) = raw_moments(&f);
            let inv_rho = 1.0 / r;
            let x = (jx + 0.5 * fx) * inv_rho;
            let y = (jy + 0.5 * fy) * inv_rho;
            rho[i] = r;
            ux[i] = x;
            uy[i] = y;
            usq[i] = 1.5 * (x * x + y * y);
            uf[i] = x * fx + y * fy;
            fxs[i] = fx;
            fys[i] = fy;
        }
    }
}

/// [`collide_lanes_by_pairs`] in place and swapped: node i's post-collision population of direction q goes
/// to lane `OPPOSITE[q]`, where it was read from (the AA pattern's store, see `in_place`).
#[inline(always)]
fn collide_lanes_in_place_by_pairs(
    m: &mut RowMoments,
    lanes: [&mut [f64]; Q],
    n: usize,
    rates: Rates,
    body_force: [f64; 2],
) {
    row_moments::<false, f64>(m, lanes.each_ref().map(|l| &**l), n, body_force, &[], &[]);
    let (wp, wm) = (rates.plus, rates.minus);
    let (ap, am) = (1.0 - 0.5 * wp, 1.0 - 0.5 * wm);
    let [l0, l1, l2, l3, l4, l5, l6, l7, l8] = lanes;
    let (rho, usq, uf) = (&m.rho[..n], &m.usq[..n], &m.uf[..n]);
    let l0 = &mut l0[..n];
    for i in 0..n {
        l0[i] = rest_update(l0[i], rho[i], usq[i], uf[i], wp, ap);
    }
    let rates = (wp, wm, ap, am);
    pair_pass_in_place::<0>(m, n, (l1, l3), W[1], rates);
    pair_pass_in_place::<1>(m, n, (l2, l4), W[2], rates);
    pair_pass_in_place::<2>(m, n, (l5, l7), W[5], rates);
    pair_pass_in_place::<3>(m, n, (l6, l8), W[6], rates);
}

/// [`pair_pass`] in place and swapped: lane q gets the opposite direction's result and the other way round.
#[inline(always)]
fn pair_pass_in_place<const PAIR: usize>(
    m: &RowMoments,
    n: usize,
    (lq, lo): (&mut [f64], &mut [f64]),
    w: f64,
    rates: (f64, f64, f64, f64),
) {
    let (lq, lo) = (&mut lq[..n], &mut lo[..n]);
    let (rho, ux, uy, usq, uf) = (&m.rho[..n], &m.ux[..n], &m.uy[..n], &m.usq[..n], &m.uf[..n]);
    let (fxs, fys) = (&m.fx[..n], &m.fy[..n]);
    for i in 0..n {
        let (cu, cf) = pair_projections::<PAIR>(ux[i], uy[i], fxs[i], fys[i]);
        let (q, o) = pair_update(lq[i], lo[i], rho[i], usq[i], uf[i], cu, cf, w, rates);
        lq[i] = o;
        lo[i] = q;
    }
}

/// [`collide_lanes`] in place and swapped (see [`collide_lanes_in_place_by_pairs`]).
#[inline(always)]
fn collide_lanes_in_place(lanes: [&mut [f64]; Q], n: usize, rates: Rates, body_force: [f64; 2]) {
    let [l0, l1, l2, l3, l4, l5, l6, l7, l8] = lanes;
    let (l0, l1, l2, l3, l4, l5, l6, l7, l8) = (
        &mut l0[..n],
        &mut l1[..n],
        &mut l2[..n],
        &mut l3[..n],
        &mut l4[..n],
        &mut l5[..n],
        &mut l6[..n],
        &mut l7[..n],
        &mut l8[..n],
    );
    for i in 0..n {
        let f = [
            l0[i], l1[i], l2[i], l3[i], l4[i], l5[i], l6[i], l7[i], l8[i],
        ];
        let post = collide(f, body_force[0], body_force[1], rates);
        l0[i] = post[0];
        l1[i] = post[3];
        l2[i] = post[4];
        l3[i] = post[1];
        l4[i] = post[2];
        l5[i] = post[7];
        l6[i] = post[8];
        l7[i] = post[5];
        l8[i] = post[6];
    }
}

/// The nine source lanes of an output row's interior nodes 1..nx-1: direction q's populations upstream of
/// them, one contiguous slice of length nx - 2 each.
#[inline(always)]
pub(super) fn source_lanes<'a, P>(src: &RowSources<'a, P>, nx: usize) -> [&'a [P]; Q] {
    std::array::from_fn(|q| {
        // Upstream of x is x - c_x: the slice for output nodes 1..nx-1 starts at 1 - c_x.
        let row = match C[q][1] {
            0 => src.here,
            1 => src.below,
            _ => src.above,
        };
        let start = q * nx + (1 - C[q][0]) as usize;
        &row[start..start + nx - 2]
    })
}

/// The nine output lanes of a row's interior nodes 1..nx-1.
#[inline(always)]
pub(super) fn output_lanes<P>(out: &mut [P], nx: usize) -> [&mut [P]; Q] {
    let mut rest = out;
    std::array::from_fn(|_| {
        let (head, tail) = std::mem::take(&mut rest).split_at_mut(nx);
        rest = tail;
        &mut head[1..nx - 1]
    })
}

/// The branch-free interior of one output row: nodes 1..nx-1, whose upstream neighbours all lie inside the
/// three source rows. Every direction reads one contiguous, equally long slice, so the loop carries no
/// bounds checks and vectorises.
#[inline(always)]
fn collide_lanes<const FORCED: bool, P: Stored>(
    src: [&[P]; Q],
    mut outs: [&mut [P]; Q],
    n: usize,
    rates: Rates,
    body_force: [f64; 2],
    force_x: &[f64],
    force_y: &[f64],
) {
    let [s0, s1, s2, s3, s4, s5, s6, s7, s8] = src;
    let (fxs, fys) = if FORCED {
        (&force_x[..n], &force_y[..n])
    } else {
        (&[][..], &[][..])
    };
    let [o0, o1, o2, o3, o4, o5, o6, o7, o8] = &mut outs;
    let (o0, o1, o2, o3, o4, o5, o6, o7, o8) = (
        &mut o0[..n],
        &mut o1[..n],
        &mut o2[..n],
        &mut o3[..n],
        &mut o4[..n],
        &mut o5[..n],
        &mut o6[..n],
        &mut o7[..n],
        &mut o8[..n],
    );
    let (s0, s1, s2, s3, s4, s5, s6, s7, s8) = (
        &s0[..n],
        &s1[..n],
        &s2[..n],
        &s3[..n],
        &s4[..n],
        &s5[..n],
        &s6[..n],
        &s7[..n],
        &s8[..n],
    );
    for i in 0..n {
        let f = [
            s0[i].load(W[0]),
            s1[i].load(W[1]),
            s2[i].load(W[2]),
            s3[i].load(W[3]),
            s4[i].load(W[4]),
            s5[i].load(W[5]),
            s6[i].load(W[6]),
            s7[i].load(W[7]),
            s8[i].load(W[8]),
        ];
        let (fx, fy) = if FORCED {
            (fxs[i] + body_force[0], fys[i] + body_force[1])
        } else {
            (body_force[0], body_force[1])
        };
        let post = collide(f, fx, fy, rates);
        o0[i] = P::keep(post[0], W[0]);
        o1[i] = P::keep(post[1], W[1]);
        o2[i] = P::keep(post[2], W[2]);
        o3[i] = P::keep(post[3], W[3]);
        o4[i] = P::keep(post[4], W[4]);
        o5[i] = P::keep(post[5], W[5]);
        o6[i] = P::keep(post[6], W[6]);
        o7[i] = P::keep(post[7], W[7]);
        o8[i] = P::keep(post[8], W[8]);
    }
}
