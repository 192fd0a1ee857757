//! A policy's self-description and the checkpoint record keyed by it.
//!
//! A [`ParamBuf`] record already refuses a different parameter manifest, but two architectures can share one
//! (e.g. the same MLP widths with tanh or ReLU). The policy record therefore starts with the policy's
//! [`PolicySpec`] (kind, architecture config, dimensions) and loading compares it first.
//!
//! Record layout (integers little-endian, written with [`ByteWriter`]):
//!
//! | field | bytes |
//! |---|---|
//! | magic `CGPOLICY` | 8 |
//! | format version (1) | u32 |
//! | spec as JSON | u32 length + UTF-8 |
//! | parameters | a [`ParamBuf`] record |

use super::error::{PolicyError, PolicyResult};
pub use super::spec::PolicySpec;
use super::traits::Policy;
use crate::nn::io::{ByteReader, ByteWriter};
use crate::nn::{NnError, ParamBuf, Scalar};

const POLICY_MAGIC: &[u8; 8] = b"CGPOLICY";
const POLICY_VERSION: u32 = 1;

impl PolicySpec {
    /// Reads the spec at the start of a policy record, leaving `r` at the parameter record.
    pub fn read_record(r: &mut ByteReader<'_>) -> PolicyResult<PolicySpec> {
        r.magic(POLICY_MAGIC, "policy")?;
        let version = r.u32("policy format version")?;
        if version != POLICY_VERSION {
            return Err(NnError::UnsupportedVersion {
                what: "policy",
                found: version,
                supported: POLICY_VERSION,
            }
            .into());
        }
        let json = r.str("policy spec")?;
        serde_json::from_str(&json).map_err(|e| PolicyError::BadSpec(e.to_string()))
    }

    /// The spec of a checkpoint made by [`save_policy`], e.g. to build the matching policy before loading it.
    pub fn from_checkpoint(bytes: &[u8]) -> PolicyResult<PolicySpec> {
        Self::read_record(&mut ByteReader::new(bytes))
    }
}

/// Appends a policy record (spec, then parameters) to `w`.
///
/// # Panics
/// If `params` does not have the policy's layout.
#[track_caller]
fn write_policy<P: Policy, T: Scalar>(policy: &P, params: &ParamBuf<T>, w: &mut ByteWriter) {
    assert_layout(policy, params);
    let json = serde_json::to_string(&policy.spec()).expect("a policy spec serialises to JSON");
    w.bytes(POLICY_MAGIC);
    w.u32(POLICY_VERSION);
    w.str(&json);
    params.write_record(w);
}

/// Reads a record written by [`write_policy`] into `params`, with `check(policy's spec, checkpoint's spec)`
/// deciding which architectures load. On error `params` is unchanged.
///
/// # Panics
/// If `params` does not have the policy's layout.
#[track_caller]
fn read_policy_checked<P: Policy, T: Scalar>(
    policy: &P,
    params: &mut ParamBuf<T>,
    r: &mut ByteReader<'_>,
    check: fn(&PolicySpec, &PolicySpec) -> PolicyResult<()>,
) -> PolicyResult<()> {
    assert_layout(policy, params);
    let found = PolicySpec::read_record(r)?;
    check(&policy.spec(), &found)?;
    // `read_record` decodes into a temporary before copying, so a failure leaves `params` intact.
    params.read_record(r)?;
    Ok(())
}

/// A standalone record read with `check`; on error (trailing bytes included) `params` is unchanged.
#[track_caller]
fn load_policy_checked<P: Policy, T: Scalar>(
    policy: &P,
    params: &mut ParamBuf<T>,
    bytes: &[u8],
    check: fn(&PolicySpec, &PolicySpec) -> PolicyResult<()>,
) -> PolicyResult<()> {
    let mut tmp = params.clone();
    let mut r = ByteReader::new(bytes);
    read_policy_checked(policy, &mut tmp, &mut r, check)?;
    r.finish()?;
    params.copy_from(&tmp);
    Ok(())
}

/// A standalone checkpoint of the policy's parameters.
#[track_caller]
pub fn save_policy<P: Policy, T: Scalar>(policy: &P, params: &ParamBuf<T>) -> Vec<u8> {
    let mut w = ByteWriter::new();
    write_policy(policy, params, &mut w);
    w.into_bytes()
}

/// Loads a checkpoint made by [`save_policy`]; errors on another architecture, precision or trailing bytes.
/// On error `params` is unchanged.
#[track_caller]
pub fn load_policy<P: Policy, T: Scalar>(
    policy: &P,
    params: &mut ParamBuf<T>,
    bytes: &[u8],
) -> PolicyResult<()> {
    load_policy_checked(policy, params, bytes, PolicySpec::check_compatible)
}

/// Loads a checkpoint of the same architecture made on another agent (see
/// [`PolicySpec::check_transferable`]): for graph policies, whose parameters do not depend on the number of
/// nodes, e.g. from CentipedeFour into CentipedeTen. On error `params` is unchanged.
#[track_caller]
pub fn load_policy_transfer<P: Policy, T: Scalar>(
    policy: &P,
    params: &mut ParamBuf<T>,
    bytes: &[u8],
) -> PolicyResult<()> {
    load_policy_checked(policy, params, bytes, PolicySpec::check_transferable)
}

#[track_caller]
fn assert_layout<P: Policy, T: Scalar>(policy: &P, params: &ParamBuf<T>) {
    assert!(
        **params.layout() == **policy.layout(),
        "parameter buffer does not have the policy's layout"
    );
}
