//! Observation-normalisation groups: which coordinates of an observation share running statistics, and how.
//!
//! An environment without groups (`EnvSpec::obs_groups == None`) is normalised per coordinate. An observer that
//! writes structured features (a graph's per-node scalars and world-frame 3-vectors) says instead which coordinates
//! pool their statistics, so that the statistics do not depend on the number of nodes and normalising a 3-vector
//! commutes with rotating it.

use serde::{Deserialize, Serialize};

/// How the coordinates of one group are normalised.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum GroupKind {
    /// Minus the running mean, divided by the running standard deviation, both pooled over all the group's
    /// coordinates; clipped to ± clip.
    Centered,
    /// 3-vectors (consecutive xyz triples) divided by their running RMS pooled over all the group's coordinates,
    /// with no mean subtracted (so rotations commute with it); the vector's norm is clipped at clip.
    Vector3,
    /// Passed through unchanged.
    Raw,
}

/// The group of every observation coordinate and each group's kind.
///
/// Reading the coordinates left to right, a coordinate of a [`GroupKind::Vector3`] group starts a triple with the
/// next two, which must belong to the same group; [`ObsGroups::check`] enforces this.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct ObsGroups {
    pub kinds: Vec<GroupKind>,
    /// `group_of[i]` is the index into `kinds` of coordinate i's group.
    pub group_of: Vec<usize>,
}

/// Why a grouping does not describe an observation.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum ObsGroupsError {
    #[error("coordinate {coordinate} is in group {group}, but there are only {groups} groups")]
    UnknownGroup {
        coordinate: usize,
        group: usize,
        groups: usize,
    },
    #[error("group {group} has no coordinates")]
    EmptyGroup { group: usize },
    #[error(
        "coordinate {coordinate} starts a 3-vector of group {group}, but the next two coordinates are not both in it"
    )]
    BrokenTriple { coordinate: usize, group: usize },
    #[error("the groups cover {got} coordinates, the observation has {expected}")]
    Length { expected: usize, got: usize },
}

impl ObsGroups {
    /// Number of observation coordinates.
    pub fn dim(&self) -> usize {
        self.group_of.len()
    }

    pub fn num_groups(&self) -> usize {
        self.kinds.len()
    }

    /// Checks that every coordinate names an existing group, every group has a coordinate and every 3-vector is
    /// complete.
    pub fn check(&self) -> Result<(), ObsGroupsError> {
        let groups = self.kinds.len();
        if let Some((coordinate, &group)) =
            self.group_of.iter().enumerate().find(|(_, &g)| g >= groups)
        {
            return Err(ObsGroupsError::UnknownGroup {
                coordinate,
                group,
                groups,
            });
        }
        if let Some(group) = (0..groups).find(|g| !self.group_of.contains(g)) {
            return Err(ObsGroupsError::EmptyGroup { group });
        }
        let mut d = 0;
        while d < self.group_of.len() {
            let group = self.group_of[d];
            if self.kinds[group] == GroupKind::Vector3 {
                if self.group_of.get(d + 1..d + 3) != Some(&[group, group][..]) {
                    return Err(ObsGroupsError::BrokenTriple {
                        coordinate: d,
                        group,
                    });
                }
                d += 3;
            } else {
                d += 1;
            }
        }
        Ok(())
    }

    /// As [`ObsGroups::check`], and that the groups cover exactly `dim` coordinates.
    pub fn check_dim(&self, dim: usize) -> Result<(), ObsGroupsError> {
        if self.dim() != dim {
            return Err(ObsGroupsError::Length {
                expected: dim,
                got: self.dim(),
            });
        }
        self.check()
    }
}

#[cfg(test)]
mod tests {
    use super::GroupKind::{Centered, Raw, Vector3};
    use super::*;

    fn groups(kinds: Vec<GroupKind>, group_of: Vec<usize>) -> ObsGroups {
        ObsGroups { kinds, group_of }
    }

    #[test]
    fn a_well_formed_grouping_passes() {
        // Two scalars sharing a group, two interleaved vector groups, a raw triple.
        let g = groups(
            vec![Centered, Vector3, Vector3, Raw],
            vec![0, 0, 1, 1, 1, 2, 2, 2, 1, 1, 1, 3, 3, 3],
        );
        assert_eq!(g.check(), Ok(()));
        assert_eq!(g.check_dim(14), Ok(()));
        assert_eq!(
            g.check_dim(13),
            Err(ObsGroupsError::Length {
                expected: 13,
                got: 14
            })
        );
    }

    #[test]
    fn malformed_groupings_name_the_coordinate_or_group() {
        assert_eq!(
            groups(vec![Centered], vec![0, 1]).check(),
            Err(ObsGroupsError::UnknownGroup {
                coordinate: 1,
                group: 1,
                groups: 1
            })
        );
        assert_eq!(
            groups(vec![Centered, Raw], vec![0, 0]).check(),
            Err(ObsGroupsError::EmptyGroup { group: 1 })
        );
        assert_eq!(
            groups(vec![Centered, Vector3], vec![0, 1, 1, 0]).check(),
            Err(ObsGroupsError::BrokenTriple {
                coordinate: 1,
                group: 1
            })
        );
        assert_eq!(
            groups(vec![Vector3], vec![0, 0, 0, 0, 0]).check(),
            Err(ObsGroupsError::BrokenTriple {
                coordinate: 3,
                group: 0
            })
        );
    }
}
