//! Which node-major row block ("slot") each node's rows occupy, so that the nodes of one group are adjacent.

use core::ops::Range;

/// The slot order of a graph: nodes sorted by group (node type), and by node index within a group.
///
/// A node-major matrix for a batch of `B` samples holds the rows of the node in slot `s` at `s·B .. (s+1)·B`.
/// Because a group's slots are consecutive, the rows of all its nodes form one contiguous block and a per-group
/// network is one GEMM over `(B · nodes of the group) × width`.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct NodeGroups {
    group_of_node: Vec<usize>,
    slot_of_node: Vec<usize>,
    node_of_slot: Vec<usize>,
    slots: Vec<Range<usize>>,
}

impl NodeGroups {
    /// Groups `group_of_node.len()` nodes into `num_groups` groups (`group_of_node[n]` is node `n`'s group).
    /// Groups may be empty.
    ///
    /// # Panics
    /// If a group index is not below `num_groups` (callers validate their graphs first).
    #[track_caller]
    pub fn new(group_of_node: &[usize], num_groups: usize) -> Self {
        for (node, &g) in group_of_node.iter().enumerate() {
            assert!(
                g < num_groups,
                "NodeGroups: node {node} has group {g}, but there are only {num_groups} groups"
            );
        }
        let mut node_of_slot: Vec<usize> = (0..group_of_node.len()).collect();
        // Stable: nodes of one group keep their relative order.
        node_of_slot.sort_by_key(|&n| group_of_node[n]);
        let mut slot_of_node = vec![0; group_of_node.len()];
        for (slot, &node) in node_of_slot.iter().enumerate() {
            slot_of_node[node] = slot;
        }
        let mut slots = Vec::with_capacity(num_groups);
        let mut start = 0;
        for g in 0..num_groups {
            let count = group_of_node.iter().filter(|&&x| x == g).count();
            slots.push(start..start + count);
            start += count;
        }
        Self {
            group_of_node: group_of_node.to_vec(),
            slot_of_node,
            node_of_slot,
            slots,
        }
    }

    /// Number of nodes (= slots).
    pub fn num_nodes(&self) -> usize {
        self.node_of_slot.len()
    }
    /// Number of groups.
    pub fn num_groups(&self) -> usize {
        self.slots.len()
    }
    /// The group of `node`.
    pub fn group(&self, node: usize) -> usize {
        self.group_of_node[node]
    }
    /// The slot of `node`.
    pub fn slot(&self, node: usize) -> usize {
        self.slot_of_node[node]
    }
    /// The node in `slot`.
    pub fn node(&self, slot: usize) -> usize {
        self.node_of_slot[slot]
    }
    /// Slot of every node, indexed by node.
    pub fn slot_of_node(&self) -> &[usize] {
        &self.slot_of_node
    }
    /// Node of every slot, indexed by slot.
    pub fn node_of_slot(&self) -> &[usize] {
        &self.node_of_slot
    }
    /// The consecutive slots of `group`.
    pub fn slots(&self, group: usize) -> Range<usize> {
        self.slots[group].clone()
    }
}

/// Rows `slots.start·batch .. slots.end·batch` of a node-major matrix: the rows of the nodes in `slots`.
pub fn block_rows(slots: &Range<usize>, batch: usize) -> Range<usize> {
    slots.start * batch..slots.end * batch
}
