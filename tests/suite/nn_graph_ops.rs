//! nn::graph blocks: slot order, feature gathering, block maps (values, adjoints), and f64 finite-difference
//! checks of every backward pass (GroupedMlp, GroupedGru, BlockMap, NodeHeads, PooledHead).

use crate::nn_common;

use std::sync::Arc;

use coordigraph::nn::gradcheck::{check_input, check_params, weighted_sum, GradCheck};
use coordigraph::nn::graph::{
    mean_pool, mean_weights, symmetric_norm_weights, BlockMap, GroupedColumns, GroupedGru,
    GroupedGruWorkspace, GroupedMlp, GroupedMlpWorkspace, NodeGroups, NodeHeads,
    NodeHeadsWorkspace, PooledHead, PooledHeadWorkspace,
};
use coordigraph::nn::{init, Gru, InputGrad, Mlp, MlpConfig, ParamBuf, ParamLayout};
use faer::{Accum, Mat, MatMut, MatRef, Par};
use nn_common::{max_abs_diff, randomize};

const SEQ: Par = Par::Seq;

/// Composite networks: ~1e-10 absolute rounding in central differences of O(1) losses.
fn opts() -> GradCheck {
    GradCheck {
        tol: 1e-6,
        ..GradCheck::default()
    }
}

/// Node types of a small test graph: 5 nodes, groups [0, 2, 1, 2, 1] (group 3 empty).
const GROUPS: [usize; 5] = [0, 2, 1, 2, 1];

#[test]
fn slots_group_nodes_of_a_type() {
    let g = NodeGroups::new(&GROUPS, 4);
    assert_eq!(g.node_of_slot(), &[0, 2, 4, 1, 3]);
    assert_eq!(g.slot_of_node(), &[0, 3, 1, 4, 2]);
    assert_eq!(
        (g.slots(0), g.slots(1), g.slots(2), g.slots(3)),
        (0..1, 1..3, 3..5, 5..5)
    );
    for n in 0..5 {
        assert_eq!(g.node(g.slot(n)), n);
        assert!(g.slots(g.group(n)).contains(&g.slot(n)));
    }
}

#[test]
#[should_panic(expected = "node 1 has group 7")]
fn slots_reject_unknown_groups() {
    NodeGroups::new(&[0, 7], 2);
}

#[test]
fn columns_are_gathered_node_major() {
    let g = NodeGroups::new(&GROUPS, 4);
    // Node n reads columns [10n, 10n + 1] (group 1 reads three columns).
    let cols: Vec<Vec<usize>> = (0..5)
        .map(|n| {
            let w = if GROUPS[n] == 1 { 3 } else { 2 };
            (0..w).map(|j| 10 * n + j).collect()
        })
        .collect();
    let gather = GroupedColumns::new(&g, &cols);
    assert_eq!(
        (gather.width(0), gather.width(1), gather.width(2)),
        (2, 3, 2)
    );
    assert_eq!(gather.min_input_width(), 43);
    let batch = 3;
    let x = Mat::<f64>::from_fn(batch, 50, |i, c| (100 * i + c) as f64);
    let mut out = Mat::<f64>::zeros(2 * batch, 3);
    gather.gather_group(1, x.as_ref(), out.as_mut());
    // Group 1 holds nodes 2 then 4.
    for i in 0..batch {
        for j in 0..3 {
            assert_eq!(out[(i, j)], x[(i, 20 + j)]);
            assert_eq!(out[(batch + i, j)], x[(i, 40 + j)]);
        }
    }
    // gather_all needs equal widths.
    let same: Vec<Vec<usize>> = (0..5).map(|n| vec![n, n + 5]).collect();
    let gather = GroupedColumns::new(&g, &same);
    let mut all = Mat::<f64>::zeros(5 * batch, 2);
    gather.gather_all(x.as_ref(), all.as_mut());
    for s in 0..5 {
        let n = g.node(s);
        for i in 0..batch {
            assert_eq!(all[(s * batch + i, 1)], x[(i, n + 5)]);
        }
    }
}

#[test]
#[should_panic(expected = "other nodes of group 2 read 2")]
fn columns_of_one_group_have_one_width() {
    let g = NodeGroups::new(&GROUPS, 4);
    let cols = vec![vec![0], vec![1, 2], vec![3], vec![4, 5, 6], vec![7]];
    GroupedColumns::new(&g, &cols);
}

#[test]
fn aggregation_weights() {
    // Star 0↔1, 0↔2, plus 1↔2: degrees 2, 2, 2 — and a pendant 3↔0: degree of 0 becomes 3.
    let senders = [0, 1, 0, 2, 1, 2, 3, 0];
    let receivers = [1, 0, 2, 0, 2, 1, 0, 3];
    let mean = mean_weights(&receivers, 4);
    assert_eq!(
        mean,
        [0.5, 1.0 / 3.0, 0.5, 1.0 / 3.0, 0.5, 0.5, 1.0 / 3.0, 1.0]
    );
    let sym = symmetric_norm_weights(&senders, &receivers, 4);
    let expect = |u: f64, v: f64| 1.0 / (u * v).sqrt();
    let want = [
        expect(3.0, 2.0),
        expect(2.0, 3.0),
        expect(3.0, 2.0),
        expect(2.0, 3.0),
        expect(2.0, 2.0),
        expect(2.0, 2.0),
        expect(1.0, 3.0),
        expect(3.0, 1.0),
    ];
    for (a, b) in sym.iter().zip(want) {
        assert!((a - b).abs() < 1e-15);
    }
}

#[test]
fn block_maps_gather_scatter_and_are_adjoint() {
    let (batch, width) = (3, 2);
    let mut rng = init::rng(11);
    let nodes = init::gaussian::<f64>(4 * batch, width, 1.0, &mut rng);
    // Edges (sender → receiver): 0→1, 2→1, 3→0.
    let (senders, receivers) = ([0, 2, 3], [1, 1, 0]);
    let gather = BlockMap::gather(4, &senders);
    let mut per_edge = Mat::<f64>::zeros(3 * batch, width);
    gather.apply(nodes.as_ref(), batch, per_edge.as_mut(), Accum::Replace);
    for (e, &u) in senders.iter().enumerate() {
        assert_eq!(
            per_edge.as_ref().subrows(e * batch, batch),
            nodes.as_ref().subrows(u * batch, batch)
        );
    }
    let weights = [0.25, 0.75, 2.0];
    let scatter = BlockMap::scatter(4, &receivers, &weights);
    let mut agg = Mat::<f64>::from_fn(4 * batch, width, |_, _| 9.0);
    scatter.apply(per_edge.as_ref(), batch, agg.as_mut(), Accum::Replace);
    for i in 0..batch {
        for j in 0..width {
            let n = |k: usize| nodes[(k * batch + i, j)];
            assert!((agg[(batch + i, j)] - (0.25 * n(0) + 0.75 * n(2))).abs() < 1e-15);
            assert!((agg[(i, j)] - 2.0 * n(3)).abs() < 1e-15);
            assert_eq!(agg[(2 * batch + i, j)], 0.0);
            assert_eq!(agg[(3 * batch + i, j)], 0.0);
        }
    }
    // Add accumulates onto what is there.
    let mut twice = agg.clone();
    scatter.apply(per_edge.as_ref(), batch, twice.as_mut(), Accum::Add);
    assert!(max_abs_diff(twice.as_ref(), (&agg * 2.0).as_ref()) < 1e-14);

    // ⟨A x, y⟩ = ⟨x, Aᵀ y⟩ for a map with repeated and weighted terms, on strided (non-contiguous) views too.
    let map = BlockMap::new(
        4,
        3,
        [
            (0, 1, 0.5),
            (2, 1, -1.5),
            (3, 0, 2.0),
            (0, 2, 1.0),
            (0, 1, 0.25),
        ],
    );
    let x = init::gaussian::<f64>(4 * batch, width, 1.0, &mut rng);
    let y = init::gaussian::<f64>(3 * batch, width, 1.0, &mut rng);
    let mut ax = Mat::<f64>::zeros(3 * batch, width);
    map.apply(x.as_ref(), batch, ax.as_mut(), Accum::Replace);
    let mut wide = Mat::<f64>::zeros(4 * batch, 2 * width);
    map.apply_transpose(
        y.as_ref(),
        batch,
        wide.as_mut().subcols_mut(width, width),
        Accum::Replace,
    );
    let aty = wide.as_ref().subcols(width, width);
    let lhs = weighted_sum(ax.as_ref(), y.as_ref());
    let rhs = weighted_sum(x.as_ref(), aty);
    assert!((lhs - rhs).abs() < 1e-12, "{lhs} vs {rhs}");

    // The transpose is the input gradient of the forward map (L = Σ c ⊙ A x), checked by differences.
    let c = init::gaussian::<f64>(3 * batch, width, 1.0, &mut rng);
    let mut grad = Mat::<f64>::zeros(4 * batch, width);
    map.apply_transpose(c.as_ref(), batch, grad.as_mut(), Accum::Replace);
    check_input(&mut x.clone(), grad.as_ref(), "x", opts(), |x| {
        let mut out = Mat::<f64>::zeros(3 * batch, width);
        map.apply(x, batch, out.as_mut(), Accum::Replace);
        weighted_sum(c.as_ref(), out.as_ref())
    })
    .assert_ok("BlockMap input");
}

/// `Accum::Replace` writes a block's first term instead of zeroing the destination first; the result must be
/// exactly that of zeroing and then adding, signed zeros included (0 + (-0) = +0), for blocks reached once,
/// several times or never, forward and transposed, on contiguous and strided destinations and one column at a
/// time, in f32 and f64.
#[test]
fn block_map_replace_equals_zeroing_then_adding_bit_for_bit() {
    fn check<T: coordigraph::nn::Scalar>(seed: u64) {
        let batch = 5;
        // Block 3 of the destination is never reached forward; source block 1 is never used (so the
        // transpose leaves it unreached); block 1 is reached three times, with a -0 weight among them.
        let map = BlockMap::new(
            4,
            4,
            [
                (0, 1, 0.5),
                (2, 1, -1.5),
                (3, 0, 2.0),
                (0, 2, 1.0),
                (0, 1, -0.0),
                (2, 0, 0.25),
            ],
        );
        let mut rng = init::rng(seed);
        let mut x = init::gaussian::<T>(4 * batch, 3, 1.0, &mut rng);
        // Signed zeros in the source: a first write of -0 must give +0, as 0 + (-0) does.
        x[(0, 0)] = T::from_f64(-0.0);
        x[(2 * batch + 1, 1)] = T::from_f64(-0.0);
        for transpose in [false, true] {
            let run = |dst: MatMut<'_, T>, accum| {
                if transpose {
                    map.apply_transpose(x.as_ref(), batch, dst, accum)
                } else {
                    map.apply(x.as_ref(), batch, dst, accum)
                }
            };
            let mut replaced = Mat::<T>::from_fn(4 * batch, 3, |_, _| T::from_f64(7.0));
            run(replaced.as_mut(), Accum::Replace);
            let mut added = Mat::<T>::zeros(4 * batch, 3);
            run(added.as_mut(), Accum::Add);
            // Strided rows (the transpose of a row-major buffer): the scalar path.
            let mut rows = Mat::<T>::from_fn(3, 4 * batch, |_, _| T::from_f64(-3.0));
            run(rows.as_mut().transpose_mut(), Accum::Replace);
            // One column at a time (`apply_column`, `apply_transpose_column`), writing and adding.
            let by_column = |start: f64, accum| {
                let mut dst = Mat::<T>::from_fn(4 * batch, 3, |_, _| T::from_f64(start));
                for j in 0..3 {
                    let src = x.col(j).try_as_col_major().unwrap().as_slice();
                    let col = dst.as_mut().col_mut(j);
                    let d = col.try_as_col_major_mut().unwrap().as_slice_mut();
                    if transpose {
                        map.apply_transpose_column(src, batch, d, accum)
                    } else {
                        map.apply_column(src, batch, d, accum)
                    }
                }
                dst
            };
            let (column_replaced, column_added) =
                (by_column(7.0, Accum::Replace), by_column(0.0, Accum::Add));
            for i in 0..4 * batch {
                for j in 0..3 {
                    let bits = |v: T| v.to_f64().to_bits();
                    assert_eq!(
                        bits(replaced[(i, j)]),
                        bits(added[(i, j)]),
                        "({i}, {j}) transpose {transpose}"
                    );
                    assert_eq!(
                        bits(rows[(j, i)]),
                        bits(added[(i, j)]),
                        "strided ({i}, {j})"
                    );
                    for (what, m) in [("replace", &column_replaced), ("add", &column_added)] {
                        assert_eq!(
                            bits(m[(i, j)]),
                            bits(added[(i, j)]),
                            "by column, {what} ({i}, {j}) transpose {transpose}"
                        );
                    }
                }
            }
        }
    }
    check::<f32>(3);
    check::<f64>(4);
}

#[test]
#[should_panic(expected = "outside 2 → 3 blocks")]
fn block_maps_reject_out_of_range_terms() {
    BlockMap::new(2, 3, [(2, 0, 1.0)]);
}

/// A GroupedMlp over the 5-node graph: one network per non-empty group.
fn grouped_mlp(layout: &mut ParamLayout, g: &NodeGroups) -> GroupedMlp {
    let nets = (0..3)
        .map(|t| {
            let mlp = Mlp::new(layout, &format!("net.{t}"), &MlpConfig::new(3, &[4], 2));
            (mlp, g.slots(t))
        })
        .collect();
    GroupedMlp::new(g.num_nodes(), nets)
}

#[test]
fn grouped_mlp_matches_per_group_networks_and_differences() {
    let g = NodeGroups::new(&GROUPS, 4);
    let mut layout = ParamLayout::new();
    let net = grouped_mlp(&mut layout, &g);
    let layout = Arc::new(layout);
    let mut rng = init::rng(3);
    let mut params = ParamBuf::<f64>::zeros(&layout);
    randomize(&mut params, 0.7, &mut rng);
    let batch = 2;
    let x = init::gaussian::<f64>(5 * batch, 3, 1.0, &mut rng);
    let c = init::gaussian::<f64>(5 * batch, 2, 1.0, &mut rng);
    let mut ws = GroupedMlpWorkspace::new(&net, batch);
    let mut out = Mat::<f64>::zeros(5 * batch, 2);
    net.forward_into(&params, &mut ws, x.as_ref(), batch, out.as_mut(), SEQ);

    // Each group's rows equal its own network on those rows.
    for t in 0..3 {
        let rows = g.slots(t).start * batch..g.slots(t).end * batch;
        let mut ws1 = coordigraph::nn::MlpWorkspace::new(&net.nets()[t], rows.len());
        let y = net.nets()[t].forward(
            &params,
            &mut ws1,
            x.as_ref().subrows(rows.start, rows.len()),
            SEQ,
        );
        assert!(max_abs_diff(y, out.as_ref().subrows(rows.start, rows.len())) == 0.0);
    }

    let mut grads = params.zeros_like();
    let mut dx = Mat::<f64>::zeros(5 * batch, 3);
    net.backward(
        &params,
        &mut grads,
        &mut ws,
        x.as_ref(),
        c.as_ref(),
        batch,
        InputGrad::Write(dx.as_mut()),
        SEQ,
    );
    let mut loss = |p: &ParamBuf<f64>, x: MatRef<'_, f64>| {
        let mut out = Mat::<f64>::zeros(5 * batch, 2);
        net.forward_into(p, &mut ws, x, batch, out.as_mut(), SEQ);
        weighted_sum(c.as_ref(), out.as_ref())
    };
    check_params(&mut params, &grads, opts(), |p| loss(p, x.as_ref()))
        .assert_ok("GroupedMlp params");
    check_input(&mut x.clone(), dx.as_ref(), "x", opts(), |x| {
        loss(&params, x)
    })
    .assert_ok("GroupedMlp input");
}

#[test]
fn grouped_mlp_leaves_uncovered_rows_alone() {
    // Only group 2 (slots 3..5) has a network.
    let g = NodeGroups::new(&GROUPS, 4);
    let mut layout = ParamLayout::new();
    let mlp = Mlp::new(&mut layout, "net", &MlpConfig::new(3, &[], 1));
    let net = GroupedMlp::new(5, vec![(mlp, g.slots(2))]);
    let layout = Arc::new(layout);
    let mut params = ParamBuf::<f64>::zeros(&layout);
    randomize(&mut params, 1.0, &mut init::rng(1));
    let batch = 2;
    let x = init::gaussian::<f64>(5 * batch, 3, 1.0, &mut init::rng(2));
    let mut ws = GroupedMlpWorkspace::new(&net, batch);
    let mut out = Mat::<f64>::from_fn(5 * batch, 1, |_, _| 7.0);
    net.forward_into(&params, &mut ws, x.as_ref(), batch, out.as_mut(), SEQ);
    let mut dx = Mat::<f64>::from_fn(5 * batch, 3, |_, _| 7.0);
    let mut grads = params.zeros_like();
    let dy = Mat::<f64>::from_fn(5 * batch, 1, |_, _| 1.0);
    net.backward(
        &params,
        &mut grads,
        &mut ws,
        x.as_ref(),
        dy.as_ref(),
        batch,
        InputGrad::Add(dx.as_mut()),
        SEQ,
    );
    for r in 0..3 * batch {
        assert_eq!(out[(r, 0)], 7.0);
        assert!((0..3).all(|j| dx[(r, j)] == 7.0));
    }
    assert!((3 * batch..5 * batch).all(|r| out[(r, 0)] != 7.0 && dx[(r, 0)] != 7.0));
}

#[test]
fn grouped_gru_gradients() {
    let g = NodeGroups::new(&GROUPS, 4);
    let mut layout = ParamLayout::new();
    let cells = (0..4)
        .map(|t| (Gru::new(&mut layout, &format!("gru.{t}"), 3, 4), g.slots(t)))
        .collect();
    let gru = GroupedGru::new(5, cells);
    let layout = Arc::new(layout);
    let mut rng = init::rng(5);
    let mut params = ParamBuf::<f64>::zeros(&layout);
    randomize(&mut params, 0.6, &mut rng);
    let batch = 3;
    let x = init::gaussian::<f64>(5 * batch, 3, 1.0, &mut rng);
    let h = init::gaussian::<f64>(5 * batch, 4, 1.0, &mut rng);
    let c = init::gaussian::<f64>(5 * batch, 4, 1.0, &mut rng);
    let mut ws = GroupedGruWorkspace::new(&gru, batch);
    let mut out = Mat::<f64>::zeros(5 * batch, 4);
    gru.forward_into(
        &params,
        &mut ws,
        x.as_ref(),
        h.as_ref(),
        batch,
        out.as_mut(),
        SEQ,
    );
    let mut grads = params.zeros_like();
    let (mut dx, mut dh) = (
        Mat::<f64>::zeros(5 * batch, 3),
        Mat::<f64>::zeros(5 * batch, 4),
    );
    gru.backward(
        &params,
        &mut grads,
        &mut ws,
        x.as_ref(),
        h.as_ref(),
        c.as_ref(),
        batch,
        InputGrad::Write(dx.as_mut()),
        InputGrad::Write(dh.as_mut()),
        SEQ,
    );
    let mut loss = |p: &ParamBuf<f64>, x: MatRef<'_, f64>, h: MatRef<'_, f64>| {
        let mut out = Mat::<f64>::zeros(5 * batch, 4);
        gru.forward_into(p, &mut ws, x, h, batch, out.as_mut(), SEQ);
        weighted_sum(c.as_ref(), out.as_ref())
    };
    check_params(&mut params, &grads, opts(), |p| {
        loss(p, x.as_ref(), h.as_ref())
    })
    .assert_ok("GroupedGru params");
    check_input(&mut x.clone(), dx.as_ref(), "x", opts(), |x| {
        loss(&params, x, h.as_ref())
    })
    .assert_ok("GroupedGru x");
    check_input(&mut h.clone(), dh.as_ref(), "h", opts(), |h| {
        loss(&params, x.as_ref(), h)
    })
    .assert_ok("GroupedGru h");
}

#[test]
fn node_heads_put_outputs_in_action_order_and_pass_differences() {
    let g = NodeGroups::new(&GROUPS, 4);
    // Slot 0 (node 0) is unactuated; node n ≥ 1 drives action (n + 1) % 4.
    let action_of_slot: Vec<Option<usize>> = (0..5)
        .map(|s| match g.node(s) {
            0 => None,
            n => Some((n + 1) % 4),
        })
        .collect();
    let mut layout = ParamLayout::new();
    let nets = (1..3)
        .map(|t| {
            let mlp = Mlp::new(
                &mut layout,
                &format!("out.{t}"),
                &MlpConfig::new(3, &[4], 1),
            );
            (mlp, g.slots(t))
        })
        .collect();
    let heads = NodeHeads::new(GroupedMlp::new(5, nets), action_of_slot.clone(), 4);
    let layout = Arc::new(layout);
    let mut rng = init::rng(8);
    let mut params = ParamBuf::<f64>::zeros(&layout);
    randomize(&mut params, 0.7, &mut rng);
    let batch = 2;
    let x = init::gaussian::<f64>(5 * batch, 3, 1.0, &mut rng);
    let mut ws = NodeHeadsWorkspace::new(&heads, batch);
    let mean = heads
        .forward(&params, &mut ws, x.as_ref(), batch, SEQ)
        .to_owned();
    assert_eq!(mean.shape(), (batch, 4));
    // Column a is the output of the network of the slot that drives a, on that slot's rows.
    for (s, a) in action_of_slot.iter().enumerate() {
        let Some(a) = *a else { continue };
        let t = GROUPS[g.node(s)];
        let net = &heads.nets().nets()[t - 1];
        let mut w1 = coordigraph::nn::MlpWorkspace::new(net, batch);
        let y = net.forward(&params, &mut w1, x.as_ref().subrows(s * batch, batch), SEQ);
        for i in 0..batch {
            assert!((y[(i, 0)] - mean[(i, a)]).abs() < 1e-14);
        }
    }

    let c = init::gaussian::<f64>(batch, 4, 1.0, &mut rng);
    let mut grads = params.zeros_like();
    let mut dx = Mat::<f64>::zeros(5 * batch, 3);
    heads.backward(
        &params,
        &mut grads,
        &mut ws,
        x.as_ref(),
        c.as_ref(),
        batch,
        InputGrad::Write(dx.as_mut()),
        SEQ,
    );
    // Slot 0 has no head: its rows get no gradient.
    assert!((0..batch).all(|i| (0..3).all(|j| dx[(i, j)] == 0.0)));
    let mut loss = |p: &ParamBuf<f64>, x: MatRef<'_, f64>| {
        let out = heads.forward(p, &mut ws, x, batch, SEQ);
        weighted_sum(c.as_ref(), out)
    };
    check_params(&mut params, &grads, opts(), |p| loss(p, x.as_ref()))
        .assert_ok("NodeHeads params");
    check_input(&mut x.clone(), dx.as_ref(), "x", opts(), |x| {
        loss(&params, x)
    })
    .assert_ok("NodeHeads input");
}

#[test]
#[should_panic(expected = "action 3 comes from no slot")]
fn node_heads_need_every_action() {
    let mut layout = ParamLayout::new();
    let mlp = Mlp::new(&mut layout, "out", &MlpConfig::new(2, &[], 1));
    let nets = GroupedMlp::new(3, vec![(mlp, 0..3)]);
    NodeHeads::new(nets, vec![Some(0), Some(2), Some(1)], 4);
}

#[test]
fn pooled_head_averages_nodes_and_passes_differences() {
    let mut layout = ParamLayout::new();
    let head = PooledHead::new(Mlp::new(&mut layout, "value", &MlpConfig::new(3, &[5], 1)));
    let layout = Arc::new(layout);
    let mut rng = init::rng(21);
    let mut params = ParamBuf::<f64>::zeros(&layout);
    randomize(&mut params, 0.7, &mut rng);
    let (batch, slots) = (3, 4);
    let x = init::gaussian::<f64>(slots * batch, 3, 1.0, &mut rng);
    let mut pooled = Mat::<f64>::zeros(batch, 3);
    mean_pool(x.as_ref(), batch, pooled.as_mut());
    for i in 0..batch {
        let want: f64 = (0..slots).map(|s| x[(s * batch + i, 1)]).sum::<f64>() / slots as f64;
        assert!((pooled[(i, 1)] - want).abs() < 1e-15);
    }
    let mut ws = PooledHeadWorkspace::new(&head, batch);
    head.forward(&params, &mut ws, x.as_ref(), batch, SEQ);
    assert!(max_abs_diff(ws.pooled(), pooled.as_ref()) < 1e-15);
    let c = init::gaussian::<f64>(batch, 1, 1.0, &mut rng);
    let mut grads = params.zeros_like();
    let mut dx = Mat::<f64>::zeros(slots * batch, 3);
    head.backward(
        &params,
        &mut grads,
        &mut ws,
        c.as_ref(),
        InputGrad::Write(dx.as_mut()),
        SEQ,
    );
    let mut loss = |p: &ParamBuf<f64>, x: MatRef<'_, f64>| {
        let v = head.forward(p, &mut ws, x, batch, SEQ);
        weighted_sum(c.as_ref(), v)
    };
    check_params(&mut params, &grads, opts(), |p| loss(p, x.as_ref()))
        .assert_ok("PooledHead params");
    check_input(&mut x.clone(), dx.as_ref(), "x", opts(), |x| {
        loss(&params, x)
    })
    .assert_ok("PooledHead input");
}
