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
    ($t:ty, $name:literal) => {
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
                <$t>::tanh(self)
            }
            #[inline]
            fn exp(self) -> Self {
                <$t>::exp(self)
            }
            #[inline]
            fn exp_m1(self) -> Self {
                <$t>::exp_m1(self)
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

impl_scalar!(f32, "f32");
impl_scalar!(f64, "f64");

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
