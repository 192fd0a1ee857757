//! The scalar types the nn layer computes in.

use faer::traits::RealField;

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
}

macro_rules! impl_scalar {
    ($t:ty, $name:literal, tanh: $tanh:path, exp_m1: $exp_m1:path) => {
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
        }
    };
}

// f64 keeps libm's functions: it is the precision of gradient checks, where accuracy matters more than speed.
impl_scalar!(f64, "f64", tanh: f64::tanh, exp_m1: f64::exp_m1);
impl_scalar!(f32, "f32", tanh: tanh_f32, exp_m1: exp_m1_f32);

/// `tanh` for f32 through one f64 `exp`: glibc's `tanhf` costs ~28 ns, which made tanh the most expensive part
/// of an MLP forward pass; this costs ~10 ns. `1 - 2/(e^{2|x|} + 1)` cancels for small `|x|`, but in f64 the
/// absolute error (~1e-16) stays far below an f32 ulp of the result for `|x| ≥ 1e-4`; below that the Taylor
/// polynomial is exact to f32 precision. Accuracy is tested against f64 (≤ 1 ulp after rounding).
#[inline]
fn tanh_f32(x: f32) -> f32 {
    let a = x.abs();
    if a < 1e-4 {
        // Written as a product so that -0 stays -0.
        return x * (1.0 - x * x / 3.0);
    }
    if a > 10.0 {
        // tanh(10) rounds to 1 in f32.
        return 1f32.copysign(x);
    }
    let e = (2.0 * a as f64).exp();
    ((1.0 - 2.0 / (e + 1.0)) as f32).copysign(x)
}

/// `exp(x) - 1` for f32 through one f64 `exp` (glibc's `expm1f` costs ~19 ns, `exp` in f64 ~8 ns); the
/// subtraction's f64 rounding error is negligible at f32 precision for `|x| ≥ 1e-5`, and the Taylor polynomial
/// covers smaller inputs.
#[inline]
fn exp_m1_f32(x: f32) -> f32 {
    if x.abs() < 1e-5 {
        return x * (1.0 + 0.5 * x);
    }
    ((x as f64).exp() - 1.0) as f32
}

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

    #[test]
    fn fast_f32_functions_are_accurate() {
        let mut worst_tanh = 0;
        let mut worst_expm1 = 0;
        // Log-spaced magnitudes from 1e-9 to 20, both signs, plus the branch boundaries.
        let mut xs: Vec<f32> = (0..20_000)
            .map(|i| 10f64.powf(-9.0 + 10.3 * i as f64 / 20_000.0) as f32)
            .collect();
        xs.extend([1e-4, 1e-5, 10.0, 0.0]);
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
        assert!(worst_tanh <= 1, "tanh: {worst_tanh} ulps");
        assert!(worst_expm1 <= 1, "exp_m1: {worst_expm1} ulps");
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
