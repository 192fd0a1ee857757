//! The rollout buffer: `num_steps × num_envs` transitions, step-major, allocated once.

/// Everything one rollout records, plus its GAE results.
pub struct Rollout {
    pub num_steps: usize,
    pub num_envs: usize,
    pub input_dim: usize,
    pub action_dim: usize,
    /// Normalised policy inputs, `(T·N) × input_dim` row-major.
    pub inputs: Vec<f32>,
    /// Sampled (unclipped) actions, `(T·N) × action_dim`.
    pub actions: Vec<f32>,
    /// Action means of the policy that acted, `(T·N) × action_dim`.
    pub means: Vec<f32>,
    pub log_probs: Vec<f64>,
    pub values: Vec<f64>,
    /// Training rewards (after scaling).
    pub rewards: Vec<f64>,
    pub terminated: Vec<bool>,
    pub truncated: Vec<bool>,
    /// V(final observation) of steps that ended by truncation.
    pub final_values: Vec<f64>,
    /// V(observation after the last step), per environment.
    pub next_values: Vec<f64>,
    pub advantages: Vec<f64>,
    pub returns: Vec<f64>,
}

impl Rollout {
    pub fn new(num_steps: usize, num_envs: usize, input_dim: usize, action_dim: usize) -> Rollout {
        let n = num_steps * num_envs;
        Rollout {
            num_steps,
            num_envs,
            input_dim,
            action_dim,
            inputs: vec![0.0; n * input_dim],
            actions: vec![0.0; n * action_dim],
            means: vec![0.0; n * action_dim],
            log_probs: vec![0.0; n],
            values: vec![0.0; n],
            rewards: vec![0.0; n],
            terminated: vec![false; n],
            truncated: vec![false; n],
            final_values: vec![0.0; n],
            next_values: vec![0.0; num_envs],
            advantages: vec![0.0; n],
            returns: vec![0.0; n],
        }
    }

    pub fn len(&self) -> usize {
        self.num_steps * self.num_envs
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Row range of step `t` (all environments).
    pub fn step_rows(&self, t: usize) -> std::ops::Range<usize> {
        t * self.num_envs..(t + 1) * self.num_envs
    }
}
