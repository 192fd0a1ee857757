//! N environments stepped in parallel by rayon workers, with automatic resets.
//!
//! Each slot owns its environment, its RNG stream (`env_rng(seed, slot)`) and its buffers, and slots never share
//! state, so the results are bit-identical for any number of threads. Buffers are allocated once; stepping
//! allocates nothing on one thread, or on a pool when called from one of its threads (the trainer runs whole
//! iterations inside the pool for this). Called from any other thread, each step is handed to the pool through
//! rayon's global injector, which allocates a block every 63 hand-offs and costs a wake-up per step. With one
//! thread the slots are stepped on the caller's thread: handing each step to a pool thread would cost a wake-up
//! per step, a sizeable share of a fast model's step.

use std::sync::Arc;

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::direction::DirectionState;
use super::error::{EnvError, EnvResult};
use super::registry::EnvMaker;
use super::spec::{env_rng, Env, EnvRng, EnvSnapshot, EnvSpec, Transition};
use crate::sim::Data;

/// A finished episode.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct EpisodeStats {
    pub slot: usize,
    pub episode_return: f64,
    pub length: usize,
    pub terminated: bool,
}

/// The state of one slot between steps: enough to continue exactly where it was.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SlotSnapshot {
    pub env: EnvSnapshot,
    pub rng: EnvRng,
    pub obs: Vec<f64>,
    pub episode_return: f64,
    pub episode_length: usize,
}

/// The state of every slot of a [`VecEnv`].
///
/// Serialised as `env_name`, `slots`, then every slot's task direction (`EnvSnapshot::direction`): a snapshot
/// written before directions existed ends after its slots and still reads (its slots get no direction state).
#[derive(Debug, Clone, PartialEq)]
pub struct VecEnvSnapshot {
    pub env_name: String,
    pub slots: Vec<SlotSnapshot>,
}

const SNAPSHOT_FIELDS: [&str; 3] = ["env_name", "slots", "directions"];

impl Serialize for VecEnvSnapshot {
    fn serialize<S: serde::Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        use serde::ser::SerializeStruct;
        let directions: Vec<Option<DirectionState>> =
            self.slots.iter().map(|slot| slot.env.direction).collect();
        let mut out = serializer.serialize_struct("VecEnvSnapshot", SNAPSHOT_FIELDS.len())?;
        out.serialize_field("env_name", &self.env_name)?;
        out.serialize_field("slots", &self.slots)?;
        out.serialize_field("directions", &directions)?;
        out.end()
    }
}

impl<'de> Deserialize<'de> for VecEnvSnapshot {
    fn deserialize<D: serde::Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        deserializer.deserialize_struct("VecEnvSnapshot", &SNAPSHOT_FIELDS, SnapshotVisitor)
    }
}

struct SnapshotVisitor;

impl<'de> serde::de::Visitor<'de> for SnapshotVisitor {
    type Value = VecEnvSnapshot;

    fn expecting(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("a vectorised environment snapshot")
    }

    fn visit_seq<A: serde::de::SeqAccess<'de>>(self, mut seq: A) -> Result<Self::Value, A::Error> {
        use serde::de::Error;
        let env_name: String = seq
            .next_element()?
            .ok_or_else(|| A::Error::invalid_length(0, &self))?;
        let slots: Vec<SlotSnapshot> = seq
            .next_element()?
            .ok_or_else(|| A::Error::invalid_length(1, &self))?;
        // Older snapshots end here; bincode (the checkpoints' encoding) reports the end of its input as an error
        // rather than as a missing element, so both mean "no directions". Checkpoint sections are CRC-checked.
        let directions: Option<Vec<Option<DirectionState>>> = seq.next_element().ok().flatten();
        with_directions(env_name, slots, directions)
    }

    fn visit_map<A: serde::de::MapAccess<'de>>(self, map: A) -> Result<Self::Value, A::Error> {
        #[derive(Deserialize)]
        #[serde(deny_unknown_fields)]
        struct Fields {
            env_name: String,
            slots: Vec<SlotSnapshot>,
            #[serde(default)]
            directions: Option<Vec<Option<DirectionState>>>,
        }
        let f = Fields::deserialize(serde::de::value::MapAccessDeserializer::new(map))?;
        with_directions(f.env_name, f.slots, f.directions)
    }
}

fn with_directions<E: serde::de::Error>(
    env_name: String,
    mut slots: Vec<SlotSnapshot>,
    directions: Option<Vec<Option<DirectionState>>>,
) -> Result<VecEnvSnapshot, E> {
    if let Some(directions) = directions {
        if directions.len() != slots.len() {
            return Err(E::custom(format!(
                "snapshot has {} slots but {} directions",
                slots.len(),
                directions.len()
            )));
        }
        for (slot, direction) in slots.iter_mut().zip(directions) {
            slot.env.direction = direction;
        }
    }
    Ok(VecEnvSnapshot { env_name, slots })
}

struct Slot {
    index: usize,
    env: Box<dyn Env>,
    rng: EnvRng,
    obs: Vec<f64>,
    final_obs: Vec<f64>,
    transition: Transition,
    episode_return: f64,
    episode_length: usize,
    finished: Option<EpisodeStats>,
    /// The simulator state at the end of the last finished episode, before the reset; kept only when asked for
    /// ([`VecEnv::keep_final_data`]).
    final_data: Option<Data>,
    keep_final_data: bool,
}

impl Slot {
    fn reset(&mut self) -> EnvResult<()> {
        self.episode_return = 0.0;
        self.episode_length = 0;
        self.finished = None;
        self.env.reset(&mut self.rng, &mut self.obs)
    }

    /// Steps; on episode end keeps the last observation in `final_obs` and resets into `obs`.
    fn step(&mut self, action: &[f64]) -> EnvResult<()> {
        self.transition = self.env.step(action, &mut self.obs)?;
        self.episode_return += self.transition.reward;
        self.episode_length += 1;
        self.finished = None;
        if self.transition.done() {
            self.final_obs.copy_from_slice(&self.obs);
            if self.keep_final_data {
                let data = self.env.data();
                match &mut self.final_data {
                    Some(kept) => kept.copy_from(data)?,
                    None => {
                        let mut kept = Data::new(data.model().clone())?;
                        kept.copy_from(data)?;
                        self.final_data = Some(kept);
                    }
                }
            }
            let stats = EpisodeStats {
                slot: self.index,
                episode_return: self.episode_return,
                length: self.episode_length,
                terminated: self.transition.terminated,
            };
            self.reset()?;
            self.finished = Some(stats);
        }
        Ok(())
    }
}

/// Owns N environments of one kind, their observation buffers and a thread pool.
pub struct VecEnv {
    slots: Vec<Slot>,
    spec: EnvSpec,
    /// All current observations, N × obs_dim row-major, gathered from the slots after each step.
    obs: Vec<f64>,
    transitions: Vec<Transition>,
    /// Shared with a trainer that runs its whole iteration inside the same pool, so stepping from a pool thread
    /// is a plain fork-join instead of a cross-thread hand-off per step.
    pool: Option<Arc<rayon::ThreadPool>>,
}

/// A thread pool for `threads` workers, or none for one thread (work then runs on the caller's thread).
pub fn thread_pool(threads: usize) -> Result<Option<Arc<rayon::ThreadPool>>, String> {
    match threads {
        0 => Err("need at least one thread".into()),
        1 => Ok(None),
        n => rayon::ThreadPoolBuilder::new()
            .num_threads(n)
            .build()
            .map(|pool| Some(Arc::new(pool)))
            .map_err(|e| format!("cannot start {n} threads: {e}")),
    }
}

impl VecEnv {
    /// Builds `count` environments from `maker`, seeded from `seed`, stepped on `threads` worker threads.
    pub fn new(maker: &EnvMaker, count: usize, seed: u64, threads: usize) -> EnvResult<VecEnv> {
        let pool = thread_pool(threads).map_err(|message| EnvError::Config {
            env: maker.name.clone(),
            message,
        })?;
        VecEnv::with_pool(maker, count, seed, pool)
    }

    /// As [`VecEnv::new`], stepping on `pool` (or on the caller's thread when `None`).
    pub fn with_pool(
        maker: &EnvMaker,
        count: usize,
        seed: u64,
        pool: Option<Arc<rayon::ThreadPool>>,
    ) -> EnvResult<VecEnv> {
        if count == 0 {
            return Err(EnvError::Config {
                env: maker.name.clone(),
                message: "need at least one environment".into(),
            });
        }
        let slots = (0..count)
            .map(|index| {
                let env = maker.build()?;
                let dim = env.spec().obs_dim;
                Ok(Slot {
                    index,
                    env,
                    rng: env_rng(seed, index as u64),
                    obs: vec![0.0; dim],
                    final_obs: vec![0.0; dim],
                    transition: Transition::default(),
                    episode_return: 0.0,
                    episode_length: 0,
                    finished: None,
                    final_data: None,
                    keep_final_data: false,
                })
            })
            .collect::<EnvResult<Vec<_>>>()?;
        let spec = slots[0].env.spec().clone();
        let mut vec_env = VecEnv {
            obs: vec![0.0; count * spec.obs_dim],
            transitions: vec![Transition::default(); count],
            slots,
            spec,
            pool,
        };
        vec_env.reset()?;
        Ok(vec_env)
    }

    pub fn spec(&self) -> &EnvSpec {
        &self.spec
    }

    pub fn len(&self) -> usize {
        self.slots.len()
    }

    pub fn is_empty(&self) -> bool {
        self.slots.is_empty()
    }

    pub fn threads(&self) -> usize {
        self.pool
            .as_ref()
            .map_or(1, |pool| pool.current_num_threads())
    }

    /// Runs `work` on every slot, on the pool or on this thread.
    fn for_each_slot<F>(&mut self, actions: Option<&[f64]>, work: F) -> EnvResult<()>
    where
        F: Fn(&mut Slot, &[f64]) -> EnvResult<()> + Sync,
    {
        let adim = self.spec.action_dim;
        let action = |i: usize| actions.map_or(&[][..], |a| &a[i * adim..(i + 1) * adim]);
        match &self.pool {
            None => self
                .slots
                .iter_mut()
                .try_for_each(|slot| work(slot, action(slot.index))),
            Some(pool) => {
                let slots = &mut self.slots;
                pool.install(|| {
                    slots
                        .par_iter_mut()
                        .try_for_each(|slot| work(slot, action(slot.index)))
                })
            }
        }?;
        let dim = self.spec.obs_dim;
        for (slot, (obs, transition)) in self
            .slots
            .iter()
            .zip(self.obs.chunks_mut(dim).zip(&mut self.transitions))
        {
            obs.copy_from_slice(&slot.obs);
            *transition = slot.transition;
        }
        Ok(())
    }

    /// Resets every environment (continuing each slot's RNG stream).
    pub fn reset(&mut self) -> EnvResult<()> {
        self.for_each_slot(None, |slot, _| slot.reset())
    }

    /// Steps every environment with its row of `actions` (N × action_dim, row-major). Finished episodes are reset
    /// automatically: `observations()` then holds the first observation of the new episode and `final_observation`
    /// the last one of the old.
    pub fn step(&mut self, actions: &[f64]) -> EnvResult<&[Transition]> {
        let expected = self.slots.len() * self.spec.action_dim;
        if actions.len() != expected {
            return Err(EnvError::ActionLength {
                env: format!("{} × {}", self.slots.len(), self.spec.name),
                expected,
                got: actions.len(),
            });
        }
        self.for_each_slot(Some(actions), |slot, action| slot.step(action))?;
        Ok(&self.transitions)
    }

    /// Current observations, N × obs_dim row-major.
    pub fn observations(&self) -> &[f64] {
        &self.obs
    }

    /// The last observation of slot `i`'s episode if it ended on the latest step.
    pub fn final_observation(&self, i: usize) -> Option<&[f64]> {
        let slot = &self.slots[i];
        slot.finished.map(|_| &slot.final_obs[..])
    }

    /// Keep (or stop keeping) a copy of each environment's simulator state at the end of an episode, before the
    /// automatic reset, for [`VecEnv::final_data`]. Off by default: it costs a state copy per finished episode.
    pub fn keep_final_data(&mut self, keep: bool) {
        for slot in &mut self.slots {
            slot.keep_final_data = keep;
            if !keep {
                slot.final_data = None;
            }
        }
    }

    /// The simulator state in which slot `i`'s episode ended, if it ended on the latest step and
    /// [`VecEnv::keep_final_data`] is on: what the environment showed before it was reset.
    pub fn final_data(&self, i: usize) -> Option<&Data> {
        let slot = &self.slots[i];
        slot.finished.and(slot.final_data.as_ref())
    }

    /// Episodes that ended on the latest step, in slot order.
    pub fn finished_episodes(&self) -> impl Iterator<Item = EpisodeStats> + '_ {
        self.slots.iter().filter_map(|slot| slot.finished)
    }

    /// Copies the state of every slot (taken between steps).
    pub fn snapshot(&self) -> VecEnvSnapshot {
        let slots = self
            .slots
            .iter()
            .map(|slot| SlotSnapshot {
                env: slot.env.snapshot(),
                rng: slot.rng.clone(),
                obs: slot.obs.clone(),
                episode_return: slot.episode_return,
                episode_length: slot.episode_length,
            })
            .collect();
        VecEnvSnapshot {
            env_name: self.spec.name.clone(),
            slots,
        }
    }

    /// Continues from a snapshot of a vectorised environment of the same kind and size.
    pub fn restore(&mut self, snapshot: &VecEnvSnapshot) -> EnvResult<()> {
        if snapshot.env_name != self.spec.name || snapshot.slots.len() != self.slots.len() {
            return Err(EnvError::Config {
                env: self.spec.name.clone(),
                message: format!(
                    "snapshot holds {} × {}, this is {} × {}",
                    snapshot.slots.len(),
                    snapshot.env_name,
                    self.slots.len(),
                    self.spec.name
                ),
            });
        }
        for (slot, saved) in self.slots.iter_mut().zip(&snapshot.slots) {
            if saved.obs.len() != slot.obs.len() {
                return Err(EnvError::ObservationLength {
                    env: self.spec.name.clone(),
                    expected: slot.obs.len(),
                    got: saved.obs.len(),
                });
            }
            slot.env.restore(&saved.env)?;
            slot.rng = saved.rng.clone();
            slot.obs.copy_from_slice(&saved.obs);
            slot.episode_return = saved.episode_return;
            slot.episode_length = saved.episode_length;
            slot.finished = None;
        }
        let dim = self.spec.obs_dim;
        for (slot, obs) in self.slots.iter().zip(self.obs.chunks_mut(dim)) {
            obs.copy_from_slice(&slot.obs);
        }
        Ok(())
    }

    /// Environment `i`, e.g. for graph features read from its simulator state.
    pub fn env(&self, i: usize) -> &dyn Env {
        self.slots[i].env.as_ref()
    }
}
