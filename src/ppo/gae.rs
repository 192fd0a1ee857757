//! Generalised advantage estimation over a `num_steps × num_envs` rollout.
//!
//! Episodes cut by the time limit are bootstrapped from the value of their final observation; episodes that
//! terminated are not. (CleanRL treats both as terminal, one of its documented flaws.)

/// One rollout's per-step inputs to GAE, each `num_steps × num_envs`, step-major.
pub struct GaeInputs<'a> {
    pub rewards: &'a [f64],
    pub values: &'a [f64],
    /// The episode ended with this step because the task's end condition was reached.
    pub terminated: &'a [bool],
    /// The episode ended with this step because of the time limit (and did not terminate).
    pub truncated: &'a [bool],
    /// V(final observation) where `truncated`, else unused.
    pub final_values: &'a [f64],
    /// V(observation after the last step), per environment.
    pub next_values: &'a [f64],
}

/// Writes advantages and returns (advantage + value), both `num_steps × num_envs`.
pub fn compute_gae(
    input: &GaeInputs<'_>,
    gamma: f64,
    lambda: f64,
    advantages: &mut [f64],
    returns: &mut [f64],
) {
    let num_envs = input.next_values.len();
    let num_steps = input.rewards.len() / num_envs;
    for env in 0..num_envs {
        let mut running = 0.0;
        for t in (0..num_steps).rev() {
            let i = t * num_envs + env;
            let ended = input.terminated[i] || input.truncated[i];
            let next_value = if input.terminated[i] {
                0.0
            } else if input.truncated[i] {
                input.final_values[i]
            } else if t + 1 == num_steps {
                input.next_values[env]
            } else {
                input.values[i + num_envs]
            };
            let delta = input.rewards[i] + gamma * next_value - input.values[i];
            running = delta + if ended { 0.0 } else { gamma * lambda * running };
            advantages[i] = running;
            returns[i] = running + input.values[i];
        }
    }
}

/// 1 − Var(returns − values) / Var(returns): how much of the return variance the value function explains.
pub fn explained_variance(values: &[f64], returns: &[f64]) -> f64 {
    let n = returns.len() as f64;
    let mean = |xs: &mut dyn Iterator<Item = f64>| xs.sum::<f64>() / n;
    let ret_mean = mean(&mut returns.iter().copied());
    let var_ret = mean(&mut returns.iter().map(|r| (r - ret_mean).powi(2)));
    let diff_mean = mean(&mut returns.iter().zip(values).map(|(r, v)| r - v));
    let var_diff = mean(
        &mut returns
            .iter()
            .zip(values)
            .map(|(r, v)| (r - v - diff_mean).powi(2)),
    );
    if var_ret == 0.0 {
        f64::NAN
    } else {
        1.0 - var_diff / var_ret
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn run(
        rewards: &[f64],
        values: &[f64],
        terminated: &[bool],
        truncated: &[bool],
        finals: &[f64],
        next: f64,
    ) -> Vec<f64> {
        let n = rewards.len();
        let (mut adv, mut ret) = (vec![0.0; n], vec![0.0; n]);
        let input = GaeInputs {
            rewards,
            values,
            terminated,
            truncated,
            final_values: finals,
            next_values: &[next],
        };
        compute_gae(&input, 0.9, 0.8, &mut adv, &mut ret);
        for i in 0..n {
            assert!((ret[i] - adv[i] - values[i]).abs() < 1e-12);
        }
        adv
    }

    #[test]
    fn matches_hand_computed_recursion() {
        // One env, three steps, no episode end: δ_t = r_t + γ V_{t+1} − V_t, A_t = δ_t + γλ A_{t+1}.
        let adv = run(
            &[1.0, 2.0, 3.0],
            &[0.5, 0.25, 1.0],
            &[false; 3],
            &[false; 3],
            &[0.0; 3],
            2.0,
        );
        let d2 = 3.0 + 0.9 * 2.0 - 1.0;
        let d1 = 2.0 + 0.9 * 1.0 - 0.25;
        let d0 = 1.0 + 0.9 * 0.25 - 0.5;
        let a2 = d2;
        let a1 = d1 + 0.72 * a2;
        let a0 = d0 + 0.72 * a1;
        for (got, want) in adv.iter().zip([a0, a1, a2]) {
            assert!((got - want).abs() < 1e-12, "{got} vs {want}");
        }
    }

    #[test]
    fn termination_does_not_bootstrap_and_truncation_does() {
        let terminated = run(
            &[1.0, 1.0],
            &[0.0, 0.0],
            &[true, false],
            &[false, false],
            &[5.0, 0.0],
            0.0,
        );
        assert_eq!(
            terminated[0], 1.0,
            "terminated step: A = r − V, no bootstrap, no carry"
        );
        let truncated = run(
            &[1.0, 1.0],
            &[0.0, 0.0],
            &[false, false],
            &[true, false],
            &[5.0, 0.0],
            0.0,
        );
        assert!(
            (truncated[0] - (1.0 + 0.9 * 5.0)).abs() < 1e-12,
            "truncated step bootstraps from V(final obs)"
        );
    }

    #[test]
    fn explained_variance_of_perfect_and_useless_values() {
        let returns = [1.0, 2.0, 3.0, 4.0];
        assert!((explained_variance(&returns, &returns) - 1.0).abs() < 1e-12);
        assert!(explained_variance(&[2.5; 4], &returns).abs() < 1e-12);
    }
}
