//! The fused stream-collide kernels: the branch-free interior row and its instruction-set dispatch.

use super::collision::{Rates, collide};
use super::stencil::{C, Q};
use super::{ForceField, RowSources};

#[inline(always)]
pub(super) fn force_at(force: &ForceField, body: [f64; 2], x: usize, y: usize) -> (f64, f64) {
    let (fx, fy) = force.at(x, y);
    (fx + body[0], fy + body[1])
}

#[inline(always)]
pub(super) fn store(out: &mut [f64], nx: usize, x: usize, f: [f64; Q]) {
    for (q, v) in f.iter().enumerate() {
        out[q * nx + x] = *v;
    }
}

/// Instruction-set dispatch of the interior loop. The loop is plain Rust; compiling a copy of it with AVX2+FMA
/// or AVX-512 enabled lets LLVM vectorise it 4 or 8 doubles wide instead of the 2 of the x86-64 baseline,
/// which makes the kernel memory-bound instead of compute-bound. Results are bit-identical across the
/// copies: Rust never contracts a * b + c into an FMA on its own.
pub(super) mod simd {
    use super::{Rates, RowSources};

    /// The widest vector extension this CPU has.
    #[derive(Clone, Copy, Debug, PartialEq, Eq)]
    pub(crate) enum Isa {
        Baseline,
        #[cfg(target_arch = "x86_64")]
        Avx2,
        #[cfg(target_arch = "x86_64")]
        Avx512,
    }

    impl Isa {
        pub(crate) fn detect() -> Self {
            #[cfg(target_arch = "x86_64")]
            {
                if std::arch::is_x86_feature_detected!("avx512f") {
                    return Isa::Avx512;
                }
                if std::arch::is_x86_feature_detected!("avx2")
                    && std::arch::is_x86_feature_detected!("fma")
                {
                    return Isa::Avx2;
                }
            }
            Isa::Baseline
        }
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    #[allow(clippy::too_many_arguments)]
    fn row_avx2<const FORCED: bool>(
        src: &RowSources<'_>,
        out: &mut [f64],
        nx: usize,
        rates: Rates,
        body_force: [f64; 2],
        force_x: &[f64],
        force_y: &[f64],
    ) {
        super::interior_row::<FORCED>(src, out, nx, rates, body_force, force_x, force_y);
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx512f")]
    #[allow(clippy::too_many_arguments)]
    fn row_avx512<const FORCED: bool>(
        src: &RowSources<'_>,
        out: &mut [f64],
        nx: usize,
        rates: Rates,
        body_force: [f64; 2],
        force_x: &[f64],
        force_y: &[f64],
    ) {
        super::interior_row::<FORCED>(src, out, nx, rates, body_force, force_x, force_y);
    }

    /// The interior loop compiled for `isa`.
    #[allow(clippy::too_many_arguments)]
    #[inline(always)]
    pub(crate) fn interior_row<const FORCED: bool>(
        isa: Isa,
        src: &RowSources<'_>,
        out: &mut [f64],
        nx: usize,
        rates: Rates,
        body_force: [f64; 2],
        force_x: &[f64],
        force_y: &[f64],
    ) {
        match isa {
            Isa::Baseline => {
                super::interior_row::<FORCED>(src, out, nx, rates, body_force, force_x, force_y)
            }
            // SAFETY: `Isa::detect` returned these variants only after the CPU reported the features the
            // functions are compiled for.
            #[cfg(target_arch = "x86_64")]
            #[allow(unsafe_code)]
            Isa::Avx2 => unsafe {
                row_avx2::<FORCED>(src, out, nx, rates, body_force, force_x, force_y)
            },
            #[cfg(target_arch = "x86_64")]
            #[allow(unsafe_code)]
            Isa::Avx512 => unsafe {
                row_avx512::<FORCED>(src, out, nx, rates, body_force, force_x, force_y)
            },
        }
    }
}

/// The branch-free interior of one output row: nodes 1..nx-1, whose upstream neighbours all lie inside the
/// three source rows. Every direction reads one contiguous, equally long slice, so the loop carries no
/// bounds checks and vectorises.
#[inline(always)]
fn interior_row<const FORCED: bool>(
    src: &RowSources<'_>,
    out: &mut [f64],
    nx: usize,
    rates: Rates,
    body_force: [f64; 2],
    force_x: &[f64],
    force_y: &[f64],
) {
    let n = nx - 2;
    fn lane(row: &[f64], nx: usize, q: usize) -> &[f64] {
        // Upstream of x is x - c_x: the slice for output nodes 1..nx-1 starts at 1 - c_x.
        let start = (1 - C[q][0]) as usize;
        &row[q * nx + start..q * nx + start + nx - 2]
    }
    let s0 = lane(src.here, nx, 0);
    let s1 = lane(src.here, nx, 1);
    let s2 = lane(src.below, nx, 2);
    let s3 = lane(src.here, nx, 3);
    let s4 = lane(src.above, nx, 4);
    let s5 = lane(src.below, nx, 5);
    let s6 = lane(src.below, nx, 6);
    let s7 = lane(src.above, nx, 7);
    let s8 = lane(src.above, nx, 8);
    let (fxs, fys) = if FORCED {
        (&force_x[1..nx - 1], &force_y[1..nx - 1])
    } else {
        (&[][..], &[][..])
    };
    let mut outs: [&mut [f64]; Q] = {
        let mut rest = out;
        std::array::from_fn(|_| {
            let (head, tail) = std::mem::take(&mut rest).split_at_mut(nx);
            rest = tail;
            &mut head[1..nx - 1]
        })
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
            s0[i], s1[i], s2[i], s3[i], s4[i], s5[i], s6[i], s7[i], s8[i],
        ];
        let (fx, fy) = if FORCED {
            (fxs[i] + body_force[0], fys[i] + body_force[1])
        } else {
            (body_force[0], body_force[1])
        };
        let post = collide(f, fx, fy, rates);
        o0[i] = post[0];
        o1[i] = post[1];
        o2[i] = post[2];
        o3[i] = post[3];
        o4[i] = post[4];
        o5[i] = post[5];
        o6[i] = post[6];
        o7[i] = post[7];
        o8[i] = post[8];
    }
}
