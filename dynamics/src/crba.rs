//! Composite rigid-body algorithm (Featherstone, RBDA §6.2), in body coordinates.

use nalgebra::DMatrix;

use crate::spatial::force_to_parent;
use crate::{Data, Model};

/// Joint-space inertia matrix `M(q)` (nv x nv, full symmetric; kg·m², kg·m or kg) for
/// `q` (dim `nv`, rad or m). Entries of joints on different branches are zero.
pub fn crba<'a>(model: &Model, data: &'a mut Data, q: &[f64]) -> &'a DMatrix<f64> {
    debug_assert!(data.fits(model), "Data was created for another model");
    debug_assert_eq!(q.len(), model.nv());
    let bodies = model.bodies.as_slice();
    let nb = bodies.len();
    let n = nb - 1;
    let work = &mut data.work[..nb];
    let q = &q[..n];
    let m = &mut data.m;
    for i in 1..nb {
        let body = &bodies[i];
        let (rot, pos) = body.local_transform(q[i - 1]);
        let w = &mut work[i];
        w.rot = rot;
        w.pos = pos;
        w.ic = body.inertia;
    }
    if model.branched {
        m.as_mut_slice().fill(0.0);
    }
    let ms = &mut m.as_mut_slice()[..n * n];
    for i in (1..nb).rev() {
        let body = &bodies[i];
        let ic = work[i].ic;
        let (mut fl, mut fa) = body.inertia_s(&ic);
        ms[(i - 1) * (n + 1)] = body.s_dot_force(&fl, &fa);
        let mut j = i;
        loop {
            // SAFETY (all unchecked accesses in this loop): `j` starts at i < nb and only
            // moves to parents, which are smaller, so j < nb == bodies.len() == work.len();
            // `j >= 1` inside, so the matrix indices are below n * n.
            let bj = unsafe { bodies.get_unchecked(j) };
            if bj.parent == 0 {
                break;
            }
            let wj = unsafe { work.get_unchecked(j) };
            (fl, fa) = force_to_parent(&wj.rot, &wj.pos, &fl, &fa);
            j = bj.parent;
            let mij = unsafe { bodies.get_unchecked(j) }.s_dot_force(&fl, &fa);
            unsafe {
                *ms.get_unchecked_mut((j - 1) * n + (i - 1)) = mij;
                *ms.get_unchecked_mut((i - 1) * n + (j - 1)) = mij;
            }
        }
        let p = body.parent;
        if p != 0 {
            let w = &work[i];
            let moved = ic.expressed_in_parent(&w.rot, &w.pos);
            // SAFETY: p < i < nb == work.len().
            unsafe { work.get_unchecked_mut(p) }.ic.add(&moved);
        }
    }
    m
}
