//! The MLP baseline (CleanRL's continuous-control agent): separate actor and critic MLPs on the flat observation.
//!
//! Parameters: `actor.l*` (observation → action mean), `critic.l*` (observation → value) and `actor.log_std`.
//! Initialisation follows CleanRL's `layer_init`: orthogonal weights with gain √2 in hidden layers, 0.01 in the
//! actor's head (initial actions stay near zero whatever the observation scale) and 1 in the critic's head;
//! zero biases.

use std::sync::Arc;

use faer::{MatRef, Par};
use rand::Rng;

use super::config::MlpPolicyConfig;
use super::error::{PolicyError, PolicyResult};
use super::gaussian::LogStd;
use super::spec::PolicySpec;
use super::traits::{OutputGrads, Policy, PolicyOutput};
use crate::nn::{InputGrad, Mlp, MlpConfig, MlpWorkspace, Param, ParamBuf, ParamLayout, Scalar};

/// Gain of orthogonal init in hidden layers.
const HIDDEN_GAIN: f64 = std::f64::consts::SQRT_2;
/// Gain of the actor's output layer.
const ACTOR_HEAD_GAIN: f64 = 0.01;
/// Gain of the critic's output layer.
const CRITIC_HEAD_GAIN: f64 = 1.0;

/// The `kind` of an MLP policy in [`PolicySpec`] and [`PolicyConfig`](super::PolicyConfig).
pub const MLP_KIND: &str = "mlp";

/// Actor MLP → action mean, critic MLP → value, state-independent log σ.
#[derive(Clone, Debug)]
pub struct MlpPolicy {
    config: MlpPolicyConfig,
    input_dim: usize,
    action_dim: usize,
    init_log_std: f64,
    actor: Mlp,
    critic: Mlp,
    log_std: LogStd,
    layout: Arc<ParamLayout>,
}

/// Forward caches of an [`MlpPolicy`]: one per network.
#[derive(Clone, Debug)]
pub struct MlpPolicyWorkspace<T> {
    actor: MlpWorkspace<T>,
    critic: MlpWorkspace<T>,
}

impl MlpPolicy {
    /// An MLP policy on `input_dim` observation features with `action_dim` actions, log σ initialised to
    /// `init_log_std`.
    pub fn new(
        config: &MlpPolicyConfig,
        input_dim: usize,
        action_dim: usize,
        init_log_std: f64,
    ) -> PolicyResult<Self> {
        config.validate().map_err(PolicyError::InvalidConfig)?;
        if input_dim == 0 || action_dim == 0 {
            return Err(PolicyError::InvalidConfig(format!(
                "input and action dimensions must be at least 1, got {input_dim} and {action_dim}"
            )));
        }
        if !init_log_std.is_finite() {
            return Err(PolicyError::InvalidConfig(format!(
                "init_log_std must be finite, got {init_log_std}"
            )));
        }
        let act = config.activation.activation();
        let mut layout = ParamLayout::new();
        let actor = Mlp::new(
            &mut layout,
            "actor",
            &MlpConfig::new(input_dim, &config.actor_hidden, action_dim).with_activation(act),
        );
        let critic = Mlp::new(
            &mut layout,
            "critic",
            &MlpConfig::new(input_dim, &config.critic_hidden, 1).with_activation(act),
        );
        let log_std = LogStd::new(&mut layout, "actor.log_std", action_dim);
        Ok(Self {
            config: config.clone(),
            input_dim,
            action_dim,
            init_log_std,
            actor,
            critic,
            log_std,
            layout: Arc::new(layout),
        })
    }

    /// Rebuilds the policy a [`PolicySpec`] describes (e.g. one read from a checkpoint).
    pub fn from_spec(spec: &PolicySpec) -> PolicyResult<Self> {
        let config: MlpPolicyConfig = spec.config_of(MLP_KIND)?;
        Self::new(&config, spec.input_dim, spec.action_dim, spec.init_log_std)
    }

    /// The architecture settings.
    pub fn config(&self) -> &MlpPolicyConfig {
        &self.config
    }
    /// The actor network (observation → action mean).
    pub fn actor(&self) -> &Mlp {
        &self.actor
    }
    /// The critic network (observation → value).
    pub fn critic(&self) -> &Mlp {
        &self.critic
    }
}

impl Policy for MlpPolicy {
    type Workspace<T: Scalar> = MlpPolicyWorkspace<T>;

    fn input_dim(&self) -> usize {
        self.input_dim
    }
    fn action_dim(&self) -> usize {
        self.action_dim
    }
    fn layout(&self) -> &Arc<ParamLayout> {
        &self.layout
    }
    fn log_std(&self) -> Param {
        self.log_std.param()
    }

    fn spec(&self) -> PolicySpec {
        PolicySpec::new(
            MLP_KIND,
            &self.config,
            self.input_dim,
            self.action_dim,
            self.init_log_std,
        )
    }

    fn init_params<T: Scalar>(&self, params: &mut ParamBuf<T>, rng: &mut impl Rng) {
        self.actor
            .init_orthogonal(params, HIDDEN_GAIN, ACTOR_HEAD_GAIN, rng);
        self.critic
            .init_orthogonal(params, HIDDEN_GAIN, CRITIC_HEAD_GAIN, rng);
        self.log_std.init(params, self.init_log_std);
    }

    fn workspace<T: Scalar>(&self, max_batch: usize) -> MlpPolicyWorkspace<T> {
        MlpPolicyWorkspace {
            actor: MlpWorkspace::new(&self.actor, max_batch),
            critic: MlpWorkspace::new(&self.critic, max_batch),
        }
    }

    #[track_caller]
    fn forward<'a, T: Scalar>(
        &self,
        params: &'a ParamBuf<T>,
        ws: &'a mut MlpPolicyWorkspace<T>,
        input: MatRef<'_, T>,
        par: Par,
    ) -> PolicyOutput<'a, T> {
        assert_eq!(input.ncols(), self.input_dim, "MlpPolicy: input width");
        let mean = self.actor.forward(params, &mut ws.actor, input, par);
        let value = self.critic.forward(params, &mut ws.critic, input, par);
        PolicyOutput {
            mean,
            log_std: self.log_std.view(params),
            value,
        }
    }

    #[track_caller]
    fn backward<T: Scalar>(
        &self,
        params: &ParamBuf<T>,
        grads: &mut ParamBuf<T>,
        ws: &mut MlpPolicyWorkspace<T>,
        input: MatRef<'_, T>,
        dout: OutputGrads<'_, T>,
        par: Par,
    ) {
        // The observation is not a learned quantity: skip its gradient (saves a GEMM per network).
        self.actor.backward(
            params,
            grads,
            &mut ws.actor,
            input,
            dout.mean,
            InputGrad::Skip,
            par,
        );
        self.critic.backward(
            params,
            grads,
            &mut ws.critic,
            input,
            dout.value,
            InputGrad::Skip,
            par,
        );
        self.log_std.backward(grads, dout.log_std);
    }
}
