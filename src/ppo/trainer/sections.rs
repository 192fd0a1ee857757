//! The trainer's state as named checkpoint sections: saved and restored whole (resume), or only the policy and
//! its normalisers taken from another run (transfer to another agent).

use super::{Trainer, TrainerState};
use crate::envs::VecEnvSnapshot;
use crate::nn::Adam;
use crate::policy::{load_policy, load_policy_transfer, save_policy, Policy};
use crate::ppo::error::{PpoError, PpoResult};
use crate::ppo::normalize::ObsNormalizer;

impl<P: Policy> Trainer<P> {
    /// The trainer's state as named checkpoint sections.
    pub fn save_sections(&self) -> PpoResult<Vec<(String, Vec<u8>)>> {
        let encode = |what: &str, e: String| PpoError::State(format!("cannot encode {what}: {e}"));
        Ok(vec![
            ("policy".into(), save_policy(&self.policy, &self.params)),
            ("adam".into(), self.adam.to_bytes()),
            (
                "trainer".into(),
                serde_json::to_vec(&self.state)
                    .map_err(|e| encode("trainer state", e.to_string()))?,
            ),
            (
                "envs".into(),
                bincode::serialize(&self.envs.snapshot())
                    .map_err(|e| encode("environments", e.to_string()))?,
            ),
        ])
    }

    /// Restores a state saved by [`Trainer::save_sections`] (looked up by name) into this trainer.
    pub fn load_sections(&mut self, section: &dyn Fn(&str) -> Option<Vec<u8>>) -> PpoResult<()> {
        let get = |name: &str| required_section(section, name);
        let mut params = self.params.clone();
        load_policy(&self.policy, &mut params, &get("policy")?)?;
        let mut adam = Adam::new(&params, *self.adam.config());
        adam.load_bytes(&get("adam")?)?;
        let state: TrainerState = serde_json::from_slice(&get("trainer")?)
            .map_err(|e| PpoError::State(format!("trainer section: {e}")))?;
        let envs: VecEnvSnapshot = bincode::deserialize(&get("envs")?)
            .map_err(|e| PpoError::State(format!("envs section: {e}")))?;
        self.envs.restore(&envs)?;
        if state.obs_norm.dim() != self.rollout.input_dim
            || state.obs_norm.stats.dim() != self.state.obs_norm.stats.dim()
            || state.reward_scaler.returns.len() != self.rollout.num_envs
        {
            return Err(PpoError::State(
                "normaliser sizes do not match this environment".into(),
            ));
        }
        if state.obs_norm.groups != self.state.obs_norm.groups {
            return Err(PpoError::State(
                "the checkpoint's observation groups are not this environment's".into(),
            ));
        }
        self.params = params;
        self.adam = adam;
        self.state = state;
        Ok(())
    }
}

impl<P: Policy> Trainer<P> {
    /// Starts from another run's policy: the policy parameters and the observation and reward statistics of
    /// its checkpoint sections, e.g. a policy trained on CentipedeFour evaluated or fine-tuned on
    /// CentipedeSix. The optimiser, schedule, counters and environments stay this trainer's own.
    ///
    /// The parameter layouts must be equal, and the observation groups must have the same kinds (graph
    /// features pool statistics per node type and feature, so any Centipede fits another).
    pub fn load_transfer(&mut self, section: &dyn Fn(&str) -> Option<Vec<u8>>) -> PpoResult<()> {
        let get = |name: &str| required_section(section, name);
        let mut params = self.params.clone();
        load_policy_transfer(&self.policy, &mut params, &get("policy")?)?;
        let source: TrainerState = serde_json::from_slice(&get("trainer")?)
            .map_err(|e| PpoError::State(format!("trainer section: {e}")))?;
        let kinds = |n: &ObsNormalizer| n.groups.as_ref().map(|g| g.kinds.clone());
        let target = &self.state.obs_norm;
        if kinds(&source.obs_norm) != kinds(target)
            || source.obs_norm.stats.dim() != target.stats.dim()
        {
            return Err(PpoError::State(format!(
                "the checkpoint's observation statistics ({} entries{}) do not fit this environment's ({} \
                 entries{}): only policies on per-node graph features transfer between agents",
                source.obs_norm.stats.dim(),
                if source.obs_norm.groups.is_some() { ", grouped" } else { "" },
                target.stats.dim(),
                if target.groups.is_some() { ", grouped" } else { "" },
            )));
        }
        self.params = params;
        self.adam = Adam::new(&self.params, *self.adam.config());
        self.state.obs_norm.stats = source.obs_norm.stats;
        self.state.reward_scaler.stats = source.reward_scaler.stats;
        Ok(())
    }
}

/// A checkpoint section that must be there.
fn required_section(section: &dyn Fn(&str) -> Option<Vec<u8>>, name: &str) -> PpoResult<Vec<u8>> {
    section(name).ok_or_else(|| PpoError::State(format!("checkpoint has no {name:?} section")))
}
