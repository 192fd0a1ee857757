//! The scalar types the nn layer computes in.

use faer::traits::RealField;

use super::fastmath;

/// A real floating-point scalar usable by every nn layer: `f32` for training, `f64` for gradient checks.
///
/// faer's [`RealField`] gives the arithmetic and what `matmul` needs; the transcendental functions, conversions
/// and byte encoding that layers, initialisers and checkpoints need are added here. Implemented for `f32` and
/// `f64` only.
pub trait Scalar:
    RealField + Copy + Default + Send + Sync + core::ops::Neg<Output = Self> + 'static
{
    /// Name written into checkpoints ("f32", "f64"), so a load into the wrong precision is an error.
    const DTYPE: &'static str;
    /// Size of one value in a little-endian checkpoint.
    const BYTES: usize;
    /// Additive identity.
    const ZERO: Self;
    /// Multiplicative identity.
    const ONE: Self;

    /// Rounds an `f64` to this precision.
    fn from_f64(v: f64) -> Self;
    /// Widens to `f64` (exact for both implementors).
    fn to_f64(self) -> f64;
    /// Hyperbolic tangent.
    fn tanh(self) -> Self;
    /// Exponential.
    fn exp(self) -> Self;
    /// `exp(x) - 1`, accurate near zero.
    fn exp_m1(self) -> Self;
    /// Square root.
    fn sqrt(self) -> Self;
    /// Absolute value.
    fn abs(self) -> Self;
    /// Neither infinite nor NaN.
    fn is_finite(self) -> bool;
    /// Appends the little-endian bytes of `self`.
    fn write_le(self, out: &mut Vec<u8>);
    /// Decodes one value; `bytes.len()` must be [`Self::BYTES`].
    fn read_le(bytes: &[u8]) -> Self;

    /// Logistic sigmoid `1 / (1 + e^-x)`, evaluated so that `exp` never overflows.
    #[inline]
    fn sigmoid(self) -> Self {
        if self >= Self::ZERO {
            Self::ONE / (Self::ONE + (-self).exp())
        } else {
            let e = self.exp();
            e / (Self::ONE + e)
        }
    }

    /// `xs[i] = tanh(xs[i])`. f64 calls libm per element; f32 runs [`fastmath::tanh`] in one vectorised loop.
    #[inline]
    fn tanh_slice(xs: &mut [Self]) {
        for x in xs {
            *x = x.tanh();
        }
    }

    /// `xs[i] = sigmoid(xs[i])`. f64 per element through libm's `exp`; f32 vectorised ([`fastmath::sigmoid`]).
    #[inline]
    fn sigmoid_slice(xs: &mut [Self]) {
        for x in xs {
            *x = x.sigmoid();
        }
    }

    /// ELU in place: `xs[i] = xs[i] > 0 ? xs[i] : α (e^xs[i] - 1)`. f64 per element through libm's `exp_m1`;
    /// f32 vectorised ([`fastmath::elu`]).
    #[inline]
    fn elu_slice(xs: &mut [Self], alpha: Self) {
        for x in xs {
            if *x <= Self::ZERO {
                *x = alpha * x.exp_m1();
            }
        }
    }
}

macro_rules! impl_scalar {
    ($t:ty, $name:literal, tanh: $tanh:path, exp_m1: $exp_m1:path, { $($extra:item)* }) => {
        impl Scalar for $t {
            const DTYPE: &'static str = $name;
            const BYTES: usize = core::mem::size_of::<$t>();
            const ZERO: Self = 0.0;
            const ONE: Self = 1.0;

            #[inline]
            fn from_f64(v: f64) -> Self {
                v as $t
            }
            #[inline]
            fn to_f64(self) -> f64 {
                self as f64
            }
            #[inline]
            fn tanh(self) -> Self {
                $tanh(self)
            }
            #[inline]
            fn exp(self) -> Self {
                <$t>::exp(self)
            }
            #[inline]
            fn exp_m1(self) -> Self {
                $exp_m1(self)
            }
            #[inline]
            fn sqrt(self) -> Self {
                <$t>::sqrt(self)
            }
            #[inline]
            fn abs(self) -> Self {
                <$t>::abs(self)
            }
            #[inline]
            fn is_finite(self) -> bool {
                <$t>::is_finite(self)
            }
            #[inline]
            fn write_le(self, out: &mut Vec<u8>) {
                out.extend_from_slice(&self.to_le_bytes());
            }
            #[inline]
            fn read_le(bytes: &[u8]) -> Self {
                let mut raw = [0u8; core::mem::size_of::<$t>()];
                raw.copy_from_slice(bytes);
                <$t>::from_le_bytes(raw)
            }
            $($extra)*
        }
    };
}

// f64 keeps libm's functions: it is the precision of gradient checks, where accuracy matters more than speed.
impl_scalar!(f64, "f64", tanh: f64::tanh, exp_m1: f64::exp_m1, {});

// f32 is the training precision: tanh, exp_m1 and sigmoid are the branch-free approximations of `fastmath`
// (≤ 2 ulp; tanh's absolute error ≤ 2e-7), which vectorise; the slice methods run them at the widest vector
// width the CPU offers. `exp` stays glibc's `expf` (correctly rounded in practice): it is not on a hot
// element-wise path.
impl_scalar!(f32, "f32", tanh: fastmath::tanh, exp_m1: fastmath::exp_m1, {
    #[inline]
    fn sigmoid(self) -> Self {
        fastmath::sigmoid(self)
    }
    #[inline]
    fn tanh_slice(xs: &mut [Self]) {
        fastmath::tanh_slice(xs);
    }
    #[inline]
    fn sigmoid_slice(xs: &mut [Self]) {
        fastmath::sigmoid_slice(xs);
    }
    #[inline]
    fn elu_slice(xs: &mut [Self], alpha: Self) {
        fastmath::elu_slice(xs, alpha);
    }
});

#[cfg(test)]
mod tests {
    use super::Scalar;

    #[test]
    fn sigmoid_is_stable_and_symmetric() {
        for x in [-800.0f64, -30.0, -1.0, 0.0, 1.0, 30.0, 800.0] {
            let s = x.sigmoid();
            assert!(s.is_finite());
            assert!((s + (-x).sigmoid() - 1.0).abs() < 1e-15);
        }
        assert_eq!(0.0f32.sigmoid(), 0.5);
    }

    /// Distance in units in the last place between two f32 of the same sign.
    fn ulps(a: f32, b: f32) -> u32 {
        (a.to_bits() as i64 - b.to_bits() as i64).unsigned_abs() as u32
    }

    /// The f32 functions are `fastmath`'s approximations (≤ 2 ulp; `tests/suite/nn_fastmath.rs` checks them densely,
    /// with absolute and relative bounds); this pins the contract down through the trait.
    #[test]
    fn fast_f32_functions_are_accurate() {
        let mut worst_tanh = 0;
        let mut worst_expm1 = 0;
        // Log-spaced magnitudes from 1e-9 to 20, both signs, plus the clamp points and zero.
        let mut xs: Vec<f32> = (0..20_000)
            .map(|i| 10f64.powf(-9.0 + 10.3 * i as f64 / 20_000.0) as f32)
            .collect();
        xs.extend([1e-8, 9.1, 18.0, 0.0]);
        for &m in &xs {
            for x in [m, -m] {
                let t = Scalar::tanh(x);
                let t_ref = (x as f64).tanh() as f32;
                worst_tanh = worst_tanh.max(ulps(t, t_ref));
                let e = Scalar::exp_m1(x);
                let e_ref = (x as f64).exp_m1() as f32;
                worst_expm1 = worst_expm1.max(ulps(e, e_ref));
            }
        }
        assert!(worst_tanh <= 2, "tanh: {worst_tanh} ulps");
        assert!(worst_expm1 <= 2, "exp_m1: {worst_expm1} ulps");
        assert_eq!(Scalar::tanh(f32::INFINITY), 1.0);
        assert_eq!(Scalar::tanh(f32::NEG_INFINITY), -1.0);
        assert!(Scalar::tanh(f32::NAN).is_nan());
        assert_eq!(Scalar::exp_m1(f32::NEG_INFINITY), -1.0);
    }

    #[test]
    fn le_round_trip() {
        let mut out = Vec::new();
        1.5f32.write_le(&mut out);
        (-2.25f64).write_le(&mut out);
        assert_eq!(out.len(), 12);
        assert_eq!(f32::read_le(&out[..4]), 1.5);
        assert_eq!(f64::read_le(&out[4..]), -2.25);
    }
}
