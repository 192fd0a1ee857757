//! The equivariant vector update `Z ← Z + Z'·C` with `C = reshape(h W + b)` computed from invariants.

use faer::{MatMut, MatRef, Par};
use rand::Rng;

use super::{col, col_mut, stack_rows, xyz};
use crate::nn::fastmath;
use crate::nn::input_grad::InputGrad;
use crate::nn::linear::Linear;
use crate::nn::params::{ParamBuf, ParamLayout};
use crate::nn::scalar::Scalar;
use crate::nn::scratch::Scratch;

/// `Z_out,r = Z_r + Z'_r C_r` per row `r`, with `Z_r` `3 × m`, `Z'_r` `3 × k` and the `k × m` coefficients
/// `C_r = reshape(h_r W + b)` from the row's invariant state `h_r` (entry `(i, c)` is column `c·k + i` of
/// `h W + b`).
///
/// `C_r` is invariant, so `Z'_r C_r` rotates with `Z'_r`: the update is equivariant and keeps the `m` channels.
/// Holds the coefficient map `{prefix}.weight` (`hidden × k·m`) and `{prefix}.bias`; its caches live in an
/// [`EquivariantUpdateWorkspace`].
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct EquivariantUpdate {
    coefficients: Linear,
    mixed: usize,
    channels: usize,
}

/// The coefficients `C` of the last forward pass and their gradient in the backward pass (`rows × k·m`).
#[derive(Clone, Debug)]
pub struct EquivariantUpdateWorkspace<T> {
    coefficients: Scratch<T>,
    dcoefficients: Scratch<T>,
}

impl<T: Scalar> EquivariantUpdateWorkspace<T> {
    /// Buffers for stacks of up to `max_rows` rows.
    pub fn new(update: &EquivariantUpdate, max_rows: usize) -> Self {
        let width = update.coefficients.output();
        Self {
            coefficients: Scratch::new(max_rows, width),
            dcoefficients: Scratch::new(max_rows, width),
        }
    }
    /// `C` of the last forward pass, `rows × k·m`.
    pub fn coefficients(&self) -> MatRef<'_, T> {
        self.coefficients.view()
    }
}

impl EquivariantUpdate {
    /// Registers `{prefix}.weight` (`hidden × k·m`) and `{prefix}.bias` (`1 × k·m`) for states of width `hidden`,
    /// `k = mixed_channels` channels of `Z'` and `m = channels` channels of `Z`.
    pub fn new(
        layout: &mut ParamLayout,
        prefix: &str,
        hidden: usize,
        mixed_channels: usize,
        channels: usize,
    ) -> Self {
        Self {
            coefficients: Linear::new(layout, prefix, hidden, mixed_channels * channels),
            mixed: mixed_channels,
            channels,
        }
    }

    /// Width of the invariant state.
    pub fn hidden(&self) -> usize {
        self.coefficients.input()
    }
    /// k: channels of `Z'`.
    pub fn mixed_channels(&self) -> usize {
        self.mixed
    }
    /// m: channels of `Z`.
    pub fn channels(&self) -> usize {
        self.channels
    }
    /// The coefficient map.
    pub fn coefficient_map(&self) -> &Linear {
        &self.coefficients
    }

    /// Orthogonal coefficient weight scaled by `gain`, zero bias.
    pub fn init_orthogonal<T: Scalar>(
        &self,
        params: &mut ParamBuf<T>,
        gain: f64,
        rng: &mut impl Rng,
    ) {
        self.coefficients.init_orthogonal(params, gain, rng);
    }

    /// `z_out = z + Z'·C(h)` for states `h` (`rows × hidden`), stacks `z_prime` (`3·rows × k`) and `z`
    /// (`3·rows × m`) into `z_out` (`3·rows × m`).
    #[allow(clippy::too_many_arguments)]
    #[track_caller]
    pub fn forward<T: Scalar>(
        &self,
        params: &ParamBuf<T>,
        ws: &mut EquivariantUpdateWorkspace<T>,
        h: MatRef<'_, T>,
        z_prime: MatRef<'_, T>,
        z: MatRef<'_, T>,
        z_out: MatMut<'_, T>,
        par: Par,
    ) {
        self.forward_scaled(params, ws, h, z_prime, z, None, z_out, par);
    }

    /// [`EquivariantUpdate::forward`] with each row's coefficients multiplied by `scale[r]` (an invariant, e.g.
    /// `1/(‖P_r‖_F + 1)` for `gram_norm: output`): `C_r = s_r · reshape(h_r W + b)`. `None` is `s = 1`.
    #[allow(clippy::too_many_arguments)]
    #[track_caller]
    pub fn forward_scaled<T: Scalar>(
        &self,
        params: &ParamBuf<T>,
        ws: &mut EquivariantUpdateWorkspace<T>,
        h: MatRef<'_, T>,
        z_prime: MatRef<'_, T>,
        z: MatRef<'_, T>,
        scale: Option<&[T]>,
        z_out: MatMut<'_, T>,
        par: Par,
    ) {
        let (k, m) = (self.mixed, self.channels);
        let rows = stack_rows(z.nrows(), "EquivariantUpdate z");
        assert_eq!(h.nrows(), rows, "EquivariantUpdate: h rows");
        assert_eq!(z.ncols(), m, "EquivariantUpdate: z width");
        assert_eq!(
            z_prime.shape(),
            (3 * rows, k),
            "EquivariantUpdate: z_prime shape"
        );
        assert_eq!(z_out.shape(), z.shape(), "EquivariantUpdate: z_out shape");
        self.coefficients_forward(params, ws, h, scale, par);
        self.apply(ws, z_prime, z, z_out);
    }

    /// The first half of [`EquivariantUpdate::forward_scaled`]: the coefficients `C = s · reshape(h W + b)` of
    /// every row into `ws` (`h` is `rows × hidden`).
    #[track_caller]
    pub fn coefficients_forward<T: Scalar>(
        &self,
        params: &ParamBuf<T>,
        ws: &mut EquivariantUpdateWorkspace<T>,
        h: MatRef<'_, T>,
        scale: Option<&[T]>,
        par: Par,
    ) {
        let rows = h.nrows();
        ws.coefficients.resize(rows, self.mixed * self.channels);
        self.coefficients
            .forward(params, h, ws.coefficients.view_mut(), par);
        if let Some(scale) = scale {
            assert_eq!(scale.len(), rows, "EquivariantUpdate: scale length");
            scale_rows(ws.coefficients.as_mut_slice(), rows, scale);
        }
    }

    /// The second half of [`EquivariantUpdate::forward_scaled`]: `z_out = z + Z'·C` with the coefficients in
    /// `ws`.
    #[track_caller]
    pub fn apply<T: Scalar>(
        &self,
        ws: &EquivariantUpdateWorkspace<T>,
        z_prime: MatRef<'_, T>,
        z: MatRef<'_, T>,
        mut z_out: MatMut<'_, T>,
    ) {
        let (k, m) = (self.mixed, self.channels);
        let rows = stack_rows(z.nrows(), "EquivariantUpdate z");
        assert_eq!(z.ncols(), m, "EquivariantUpdate: z width");
        assert_eq!(
            z_prime.shape(),
            (3 * rows, k),
            "EquivariantUpdate: z_prime shape"
        );
        assert_eq!(z_out.shape(), z.shape(), "EquivariantUpdate: z_out shape");
        assert_eq!(
            (ws.coefficients.nrows(), ws.coefficients.ncols()),
            (rows, k * m),
            "EquivariantUpdate: coefficients of another batch"
        );
        z_out.copy_from(z);
        let coefficients = ws.coefficients.view();
        fastmath::vectorize(
            #[inline(always)]
            || {
                for c in 0..m {
                    let out = col_mut(z_out.as_mut(), c);
                    let (ox, rest) = out[..3 * rows].split_at_mut(rows);
                    let (oy, oz) = rest.split_at_mut(rows);
                    for i in 0..k {
                        let (xi, yi, zi) = xyz(col(z_prime, i), rows);
                        let ci = &col(coefficients, c * k + i)[..rows];
                        for r in 0..rows {
                            ox[r] += xi[r] * ci[r];
                            oy[r] += yi[r] * ci[r];
                            oz[r] += zi[r] * ci[r];
                        }
                    }
                }
            },
        );
    }

    /// Backward pass for the last forward on `ws`, given `dz_out = dL/dz_out`: accumulates the coefficient map's
    /// gradients, and writes or adds dL/dh, dL/dz_prime and dL/dz (`= dz_out`) unless skipped. `h` and `z_prime`
    /// must be that forward's inputs.
    #[allow(clippy::too_many_arguments)]
    #[track_caller]
    pub fn backward<T: Scalar>(
        &self,
        params: &ParamBuf<T>,
        grads: &mut ParamBuf<T>,
        ws: &mut EquivariantUpdateWorkspace<T>,
        h: MatRef<'_, T>,
        z_prime: MatRef<'_, T>,
        dz_out: MatRef<'_, T>,
        dh: InputGrad<'_, T>,
        dz_prime: InputGrad<'_, T>,
        dz: InputGrad<'_, T>,
        par: Par,
    ) {
        self.backward_scaled(
            params, grads, ws, h, z_prime, dz_out, None, dh, dz_prime, dz, par,
        );
    }

    /// Backward pass for the last [`EquivariantUpdate::forward_scaled`] on `ws` with the same `scale`. Besides
    /// [`EquivariantUpdate::backward`]'s gradients, `scale = Some((s, ds))` adds `dL/ds_r` to `ds[r]`.
    #[allow(clippy::too_many_arguments)]
    #[track_caller]
    pub fn backward_scaled<T: Scalar>(
        &self,
        params: &ParamBuf<T>,
        grads: &mut ParamBuf<T>,
        ws: &mut EquivariantUpdateWorkspace<T>,
        h: MatRef<'_, T>,
        z_prime: MatRef<'_, T>,
        dz_out: MatRef<'_, T>,
        scale: Option<(&[T], &mut [T])>,
        dh: InputGrad<'_, T>,
        dz_prime: InputGrad<'_, T>,
        dz: InputGrad<'_, T>,
        par: Par,
    ) {
        let (k, m) = (self.mixed, self.channels);
        let rows = stack_rows(dz_out.nrows(), "EquivariantUpdate dz_out");
        assert_eq!(dz_out.ncols(), m, "EquivariantUpdate: dz_out width");
        assert_eq!(
            z_prime.shape(),
            (3 * rows, k),
            "EquivariantUpdate: z_prime shape"
        );
        assert_eq!(
            ws.coefficients.nrows(),
            rows,
            "EquivariantUpdate: backward rows differ from the forward pass"
        );
        self.backward_vectors(ws, z_prime, dz_out, scale, dz_prime, dz);
        self.backward_coefficients(params, grads, ws, h, dh, par);
    }

    /// The first half of [`EquivariantUpdate::backward_scaled`] (the adjoint of [`EquivariantUpdate::apply`]):
    /// dL/dC into `ws`, dL/dz_prime and dL/dz, and with `scale` dL/ds.
    #[track_caller]
    pub fn backward_vectors<T: Scalar>(
        &self,
        ws: &mut EquivariantUpdateWorkspace<T>,
        z_prime: MatRef<'_, T>,
        dz_out: MatRef<'_, T>,
        scale: Option<(&[T], &mut [T])>,
        dz_prime: InputGrad<'_, T>,
        dz: InputGrad<'_, T>,
    ) {
        let (k, m) = (self.mixed, self.channels);
        let rows = stack_rows(dz_out.nrows(), "EquivariantUpdate dz_out");
        assert_eq!(
            ws.coefficients.nrows(),
            rows,
            "EquivariantUpdate: backward rows differ from the forward pass"
        );
        ws.dcoefficients.resize(rows, k * m);
        let mut dcoefficients = ws.dcoefficients.view_mut();
        fastmath::vectorize(
            #[inline(always)]
            || {
                for c in 0..m {
                    let (gx, gy, gz) = xyz(col(dz_out, c), rows);
                    for i in 0..k {
                        let (xi, yi, zi) = xyz(col(z_prime, i), rows);
                        let out = &mut col_mut(dcoefficients.as_mut(), c * k + i)[..rows];
                        for r in 0..rows {
                            out[r] = gx[r] * xi[r] + gy[r] * yi[r] + gz[r] * zi[r];
                        }
                    }
                }
            },
        );
        if let Some((mut dzp, accum)) = dz_prime.into_parts() {
            assert_eq!(
                dzp.shape(),
                z_prime.shape(),
                "EquivariantUpdate: dz_prime shape"
            );
            if accum == faer::Accum::Replace {
                dzp.fill(T::ZERO);
            }
            let coefficients = ws.coefficients.view();
            fastmath::vectorize(
                #[inline(always)]
                || {
                    for i in 0..k {
                        let out = col_mut(dzp.as_mut(), i);
                        let (ox, rest) = out[..3 * rows].split_at_mut(rows);
                        let (oy, oz) = rest.split_at_mut(rows);
                        for c in 0..m {
                            let (gx, gy, gz) = xyz(col(dz_out, c), rows);
                            let ci = &col(coefficients, c * k + i)[..rows];
                            for r in 0..rows {
                                ox[r] += gx[r] * ci[r];
                                oy[r] += gy[r] * ci[r];
                                oz[r] += gz[r] * ci[r];
                            }
                        }
                    }
                },
            );
        }
        if let Some((mut dz, accum)) = dz.into_parts() {
            assert_eq!(dz.shape(), dz_out.shape(), "EquivariantUpdate: dz shape");
            match accum {
                faer::Accum::Replace => dz.copy_from(dz_out),
                faer::Accum::Add => faer::zip!(dz, dz_out).for_each(|faer::unzip!(d, g)| *d += *g),
            }
        }
        if let Some((scale, dscale)) = scale {
            assert_eq!(scale.len(), rows, "EquivariantUpdate: scale length");
            assert_eq!(dscale.len(), rows, "EquivariantUpdate: dscale length");
            // C = s·C_raw: dL/ds = Σ dC ⊙ C / s, and dL/dC_raw = s·dC.
            let (c, dc) = (ws.coefficients.as_slice(), ws.dcoefficients.as_mut_slice());
            fastmath::vectorize(
                #[inline(always)]
                || {
                    for (cc, dcc) in c.chunks_exact(rows).zip(dc.chunks_exact(rows)) {
                        for ((d, (&cv, &dv)), &sv) in
                            dscale.iter_mut().zip(cc.iter().zip(dcc)).zip(scale)
                        {
                            *d += dv * cv / sv;
                        }
                    }
                },
            );
            scale_rows(dc, rows, scale);
        }
    }

    /// The second half of [`EquivariantUpdate::backward_scaled`]: the coefficient map's gradients and dL/dh
    /// from the dL/dC that [`EquivariantUpdate::backward_vectors`] left in `ws`.
    #[track_caller]
    pub fn backward_coefficients<T: Scalar>(
        &self,
        params: &ParamBuf<T>,
        grads: &mut ParamBuf<T>,
        ws: &EquivariantUpdateWorkspace<T>,
        h: MatRef<'_, T>,
        dh: InputGrad<'_, T>,
        par: Par,
    ) {
        self.coefficients
            .backward(params, grads, h, ws.dcoefficients.view(), dh, par);
    }
}

/// Multiplies row `r` of a column-major `rows × _` matrix (its elements `data`) by `scale[r]`.
fn scale_rows<T: Scalar>(data: &mut [T], rows: usize, scale: &[T]) {
    if rows == 0 {
        return;
    }
    fastmath::vectorize(
        #[inline(always)]
        || {
            for column in data.chunks_exact_mut(rows) {
                for (v, &s) in column.iter_mut().zip(scale) {
                    *v *= s;
                }
            }
        },
    );
}
