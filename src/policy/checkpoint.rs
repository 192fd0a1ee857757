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

use serde::{Deserialize, Serialize};

use super::error::{PolicyError, PolicyResult};
use super::traits::Policy;
use crate::nn::io::{ByteReader, ByteWriter};
use crate::nn::{NnError, ParamBuf, Scalar};

const POLICY_MAGIC: &[u8; 8] = b"CGPOLICY";
const POLICY_VERSION: u32 = 1;

/// Everything needed to rebuild a policy of the same architecture: its kind, its architecture config and its
/// input and action dimensions, plus the log σ it was initialised with.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PolicySpec {
    /// Short name of the architecture ("mlp", ...), as in [`PolicyConfig::kind`](super::PolicyConfig::kind).
    pub kind: String,
    /// The architecture's own config, serialised.
    pub config: serde_json::Value,
    /// Width of the per-sample input features.
    pub input_dim: usize,
    /// Action dimension.
    pub action_dim: usize,
    /// Initial log σ. Not part of the architecture: a checkpoint loads into a policy initialised differently.
    pub init_log_std: f64,
}

impl PolicySpec {
    /// The spec of a policy of `kind` with architecture settings `config`.
    pub fn new<C: Serialize>(
        kind: &str,
        config: &C,
        input_dim: usize,
        action_dim: usize,
        init_log_std: f64,
    ) -> PolicySpec {
        PolicySpec {
            kind: kind.to_string(),
            config: serde_json::to_value(config).expect("a policy config serialises to JSON"),
            input_dim,
            action_dim,
            init_log_std,
        }
    }

    /// The architecture settings of a spec that must be of `kind`; errors name the kind found or the bad key.
    pub fn config_of<C: serde::de::DeserializeOwned>(&self, kind: &str) -> PolicyResult<C> {
        if self.kind != kind {
            return Err(PolicyError::BadSpec(format!(
                "expected kind `{kind}`, got `{}`",
                self.kind
            )));
        }
        serde_json::from_value(self.config.clone())
            .map_err(|e| PolicyError::BadSpec(format!("{kind} config: {e}")))
    }

    /// True when parameters of `other` mean the same thing in `self`: same kind, config and dimensions.
    pub fn same_architecture(&self, other: &PolicySpec) -> bool {
        self.kind == other.kind
            && self.config == other.config
            && self.input_dim == other.input_dim
            && self.action_dim == other.action_dim
    }

    /// One line for messages: `mlp (input 11, actions 3) {"activation":"tanh",...}`.
    pub fn describe(&self) -> String {
        format!(
            "{} (input {}, actions {}) {}",
            self.kind, self.input_dim, self.action_dim, self.config
        )
    }

    /// Errors with [`PolicyError::ArchitectureMismatch`] unless `found` (from a checkpoint) fits `self`.
    pub fn check_compatible(&self, found: &PolicySpec) -> PolicyResult<()> {
        if self.same_architecture(found) {
            Ok(())
        } else {
            Err(PolicyError::ArchitectureMismatch {
                expected: self.describe(),
                found: found.describe(),
            })
        }
    }

    /// Errors unless a checkpoint with spec `found`, made on another agent, loads into a policy with this spec:
    /// same kind and architecture settings; input width and action count may differ (the parameter layouts
    /// are compared when the parameters load).
    pub fn check_transferable(&self, found: &PolicySpec) -> PolicyResult<()> {
        if self.kind == found.kind && self.config == found.config {
            Ok(())
        } else {
            Err(PolicyError::ArchitectureMismatch {
                expected: self.describe(),
                found: found.describe(),
            })
        }
    }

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

/// Appends a policy record (spec, then parameters) to `w`, for embedding in a larger checkpoint.
///
/// # Panics
/// If `params` does not have the policy's layout.
#[track_caller]
pub fn write_policy<P: Policy, T: Scalar>(policy: &P, params: &ParamBuf<T>, w: &mut ByteWriter) {
    assert_layout(policy, params);
    let json = serde_json::to_string(&policy.spec()).expect("a policy spec serialises to JSON");
    w.bytes(POLICY_MAGIC);
    w.u32(POLICY_VERSION);
    w.str(&json);
    params.write_record(w);
}

/// Reads a record written by [`write_policy`] into `params`, after checking that the checkpoint's architecture
/// is the policy's. On error `params` is unchanged.
///
/// # Panics
/// If `params` does not have the policy's layout.
#[track_caller]
pub fn read_policy<P: Policy, T: Scalar>(
    policy: &P,
    params: &mut ParamBuf<T>,
    r: &mut ByteReader<'_>,
) -> PolicyResult<()> {
    read_policy_checked(policy, params, r, PolicySpec::check_compatible)
}

/// [`read_policy`] with `check(policy's spec, checkpoint's spec)` deciding which architectures load.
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
