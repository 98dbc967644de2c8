//! Table-driven tests for every branch of every scheme, then property tests.

use super::*;
use proptest::prelude::*;
use Move::{Down as D, Left as L, Right as R, Up as U};

/// A human whose decoders say `fc` and `bp`, with posteriors that make `pp` the fused argmax.
fn human(fc: Move, bp: Move, pp: Move, gives_input: bool) -> HumanOutput {
    let mut p_fc = [0.1f32; 4];
    let mut p_bp = [0.1f32; 4];
    p_fc[fc.index()] = 0.5;
    p_bp[bp.index()] = 0.5;
    // Tilt the fused argmax to `pp` without changing either decoder's argmax.
    if pp != fc && pp != bp {
        p_fc[pp.index()] = 0.45;
        p_bp[pp.index()] = 0.45;
    } else if fc != bp {
        let other = if pp == fc { bp } else { fc };
        let (pw, po) = if pp == fc {
            (&mut p_fc, &mut p_bp)
        } else {
            (&mut p_bp, &mut p_fc)
        };
        pw[other.index()] = 0.05;
        po[pp.index()] = 0.3;
    }
    let h = HumanOutput {
        a_fc: fc,
        a_bp: bp,
        p_fc,
        p_bp,
        gives_input,
        intent: fc,
    };
    assert_eq!(Move::argmax(&h.p_fc), fc, "test fixture");
    assert_eq!(Move::argmax(&h.p_bp), bp, "test fixture");
    assert_eq!(h.a_pp(), pp, "test fixture");
    h
}

fn td3(a: Move) -> MachineOutput {
    let mut proto = [-1.0; 4];
    proto[a.index()] = 1.0;
    MachineOutput { action: a, proto }
}

fn blocker(risky: &[Move]) -> BlockerOutput {
    let mut risk = [0.1f32; 4];
    for m in risky {
        risk[m.index()] = 0.9;
    }
    BlockerOutput::from_risk(risk, 0.5)
}

fn inputs(h: HumanOutput, r: Move, risky: &[Move]) -> StepInputs {
    StepInputs {
        human: Some(h),
        td3: Some(td3(r)),
        blocker: Some(blocker(risky)),
    }
}

struct Case {
    scheme: Scheme,
    h: (Move, Move, Move, bool),
    r: Move,
    risky: &'static [Move],
    want: (Option<Move>, Layer, Authority, bool),
}

fn check(cases: &[Case]) {
    for (i, c) in cases.iter().enumerate() {
        let inp = inputs(human(c.h.0, c.h.1, c.h.2, c.h.3), c.r, c.risky);
        let d = decide(c.scheme, &TreeConfig::default(), &inp);
        assert_eq!(
            (d.executed, d.layer, d.authority, d.vetoed),
            c.want,
            "case {i}: {} fc={} bp={} pp={} input={} r={} risky={:?}",
            c.scheme,
            c.h.0,
            c.h.1,
            c.h.2,
            c.h.3,
            c.r,
            c.risky
        );
        assert!(!d.unguarded);
    }
}

use Authority::{Human as AH, None as AN, Shared as AS, Td3 as AT};
use Layer::{
    Agreement as LA, Arbitration as LR, Fallback as LF, Fused as LP, Td3 as LT, Veto as LV,
};

#[test]
fn td3_and_eeg_schemes() {
    check(&[
        // TD3: a_r whatever the human and the blocker say.
        Case {
            scheme: Scheme::Td3,
            h: (L, L, L, true),
            r: U,
            risky: &[U],
            want: (Some(U), LT, AT, false),
        },
        // EEG-NB: a_pp, never blocked, human authority even when it equals a_r.
        Case {
            scheme: Scheme::EegNb,
            h: (L, R, R, false),
            r: U,
            risky: &[R],
            want: (Some(R), LP, AH, false),
        },
        Case {
            scheme: Scheme::EegNb,
            h: (U, U, U, false),
            r: U,
            risky: &[],
            want: (Some(U), LP, AH, false),
        },
        // EEG-FB: a_pp passes when safe, a risky one is replaced by a_r.
        Case {
            scheme: Scheme::EegFb,
            h: (L, R, L, false),
            r: U,
            risky: &[],
            want: (Some(L), LP, AH, false),
        },
        Case {
            scheme: Scheme::EegFb,
            h: (L, R, L, false),
            r: U,
            risky: &[L],
            want: (Some(U), LV, AT, true),
        },
        // ... even when a_r is risky too (the paper's fallback is a_r).
        Case {
            scheme: Scheme::EegFb,
            h: (L, R, L, false),
            r: U,
            risky: &[L, U],
            want: (Some(U), LV, AT, true),
        },
    ]);
}

#[test]
fn copilot_tree_without_blocker() {
    check(&[
        // Decoders agree: take it (shared when TD3 agrees too).
        Case {
            scheme: Scheme::CoNb,
            h: (L, L, L, false),
            r: U,
            risky: &[L],
            want: (Some(L), LA, AH, false),
        },
        Case {
            scheme: Scheme::CoNb,
            h: (L, L, L, false),
            r: L,
            risky: &[],
            want: (Some(L), LA, AS, false),
        },
        // Disagree, a_r equals one of them: a_r.
        Case {
            scheme: Scheme::CoNb,
            h: (L, R, L, false),
            r: R,
            risky: &[R],
            want: (Some(R), LR, AS, false),
        },
        Case {
            scheme: Scheme::CoNb,
            h: (L, R, R, false),
            r: L,
            risky: &[],
            want: (Some(L), LR, AS, false),
        },
        // Disagree, a_r matches neither: a_pp.
        Case {
            scheme: Scheme::CoNb,
            h: (L, R, R, false),
            r: U,
            risky: &[R],
            want: (Some(R), LP, AH, false),
        },
        // a_pp outside both decoders and equal to a_r: shared.
        Case {
            scheme: Scheme::CoNb,
            h: (L, R, U, false),
            r: U,
            risky: &[],
            want: (Some(L), LR, AS, false),
        }
        .fixup(),
    ]);
}

impl Case {
    /// With a_r = U and decoders L/R, the arbitration branch cannot fire: the fused branch runs
    /// and a_pp = U coincides with a_r.
    fn fixup(self) -> Case {
        Case {
            want: (Some(U), LP, AS, false),
            ..self
        }
    }
}

#[test]
fn copilot_tree_with_partial_blocker() {
    check(&[
        // Co-PPB checks only the fused branch.
        Case {
            scheme: Scheme::CoPpb,
            h: (L, L, L, false),
            r: U,
            risky: &[L],
            want: (Some(L), LA, AH, false),
        },
        Case {
            scheme: Scheme::CoPpb,
            h: (L, R, L, false),
            r: R,
            risky: &[R],
            want: (Some(R), LR, AS, false),
        },
        Case {
            scheme: Scheme::CoPpb,
            h: (L, R, R, false),
            r: U,
            risky: &[R],
            want: (Some(U), LV, AT, true),
        },
        Case {
            scheme: Scheme::CoPpb,
            h: (L, R, R, false),
            r: U,
            risky: &[],
            want: (Some(R), LP, AH, false),
        },
    ]);
}

#[test]
fn copilot_tree_with_full_blocker() {
    check(&[
        Case {
            scheme: Scheme::CoFb,
            h: (L, L, L, false),
            r: U,
            risky: &[],
            want: (Some(L), LA, AH, false),
        },
        Case {
            scheme: Scheme::CoFb,
            h: (L, L, L, false),
            r: U,
            risky: &[L],
            want: (Some(U), LV, AT, true),
        },
        Case {
            scheme: Scheme::CoFb,
            h: (L, R, L, false),
            r: R,
            risky: &[L],
            want: (Some(R), LR, AS, false),
        },
        Case {
            scheme: Scheme::CoFb,
            h: (L, R, L, false),
            r: R,
            risky: &[R],
            want: (Some(R), LV, AT, true),
        },
        Case {
            scheme: Scheme::CoFb,
            h: (L, R, R, false),
            r: D,
            risky: &[R],
            want: (Some(D), LV, AT, true),
        },
        Case {
            scheme: Scheme::CoFb,
            h: (L, R, R, false),
            r: D,
            risky: &[L],
            want: (Some(R), LP, AH, false),
        },
    ]);
}

#[test]
fn switching_schemes() {
    check(&[
        // No human input: TD3 in full control, unchecked.
        Case {
            scheme: Scheme::CoFbSp,
            h: (L, L, L, false),
            r: U,
            risky: &[U],
            want: (Some(U), LT, AT, false),
        },
        // Input: Co-FB.
        Case {
            scheme: Scheme::CoFbSp,
            h: (L, L, L, true),
            r: U,
            risky: &[],
            want: (Some(L), LA, AH, false),
        },
        Case {
            scheme: Scheme::CoFbSp,
            h: (L, L, L, true),
            r: U,
            risky: &[L],
            want: (Some(U), LV, AT, true),
        },
        Case {
            scheme: Scheme::EegNbSc,
            h: (L, R, R, false),
            r: U,
            risky: &[U],
            want: (Some(U), LT, AT, false),
        },
        Case {
            scheme: Scheme::EegNbSc,
            h: (L, R, R, true),
            r: U,
            risky: &[R],
            want: (Some(R), LP, AH, false),
        },
    ]);
}

#[test]
fn veto_replacement_can_go_safe() {
    let cfg = TreeConfig {
        veto_replacement: VetoReplacement::Td3ThenSafest,
        ..TreeConfig::default()
    };
    let inp = inputs(human(L, L, L, false), U, &[L, U]);
    let d = decide(Scheme::CoFb, &cfg, &inp);
    assert!(d.vetoed);
    assert!(matches!(d.executed, Some(R) | Some(D)));
    assert_eq!(d.layer, LF);
    assert_eq!(d.authority, AN);
    // a_r safe: a_r.
    let inp = inputs(human(L, L, L, false), U, &[L]);
    assert_eq!(decide(Scheme::CoFb, &cfg, &inp).executed, Some(U));
}

#[test]
fn missing_human_leaves_td3_in_control_under_guard() {
    let mut inp = inputs(human(L, L, L, false), U, &[]);
    inp.human = None;
    for s in Scheme::ALL {
        let d = decide(s, &TreeConfig::default(), &inp);
        assert_eq!(
            (d.executed, d.layer, d.authority, d.vetoed),
            (Some(U), LF, AT, false),
            "{s}"
        );
    }
    inp.blocker = Some(blocker(&[U, L]));
    let d = decide(Scheme::CoFb, &TreeConfig::default(), &inp);
    assert!(d.vetoed);
    assert!(matches!(d.executed, Some(R) | Some(D)));
}

#[test]
fn missing_td3_falls_back_to_eeg_with_full_blocker() {
    let mut inp = inputs(human(L, R, R, false), U, &[]);
    inp.td3 = None;
    for s in Scheme::ALL {
        let d = decide(s, &TreeConfig::default(), &inp);
        assert_eq!((d.executed, d.authority), (Some(R), AH), "{s}");
    }
    inp.blocker = Some(blocker(&[R]));
    let d = decide(Scheme::Td3, &TreeConfig::default(), &inp);
    assert!(d.vetoed);
    assert_ne!(d.executed, Some(R));
    assert!(d.executed.is_some());
}

#[test]
fn missing_blocker_halts_or_runs_unguarded() {
    let mut inp = inputs(human(L, L, L, false), U, &[]);
    inp.blocker = None;
    let halt = TreeConfig::default();
    let d = decide(Scheme::CoFb, &halt, &inp);
    assert_eq!((d.executed, d.layer), (None, Layer::Halt));
    // Schemes that never consult the blocker do not care.
    let d = decide(Scheme::CoNb, &halt, &inp);
    assert_eq!((d.executed, d.unguarded), (Some(L), false));
    let d = decide(Scheme::Td3, &halt, &inp);
    assert_eq!(d.executed, Some(U));
    // Co-PPB only needs it for the fused branch.
    assert_eq!(decide(Scheme::CoPpb, &halt, &inp).executed, Some(L));
    let open = TreeConfig {
        blocker_missing: BlockerMissing::Unguarded,
        ..TreeConfig::default()
    };
    let d = decide(Scheme::CoFb, &open, &inp);
    assert_eq!((d.executed, d.unguarded), (Some(L), true));
    inp.human = None;
    inp.td3 = None;
    assert_eq!(decide(Scheme::CoFb, &open, &inp).executed, None);
}

fn arb_move() -> impl Strategy<Value = Move> {
    (0usize..4).prop_map(|i| Move::ALL[i])
}

fn arb_posterior() -> impl Strategy<Value = [f32; 4]> {
    proptest::array::uniform4(0.001f32..1.0).prop_map(|v| {
        let s: f32 = v.iter().sum();
        v.map(|x| x / s)
    })
}

prop_compose! {
    fn arb_inputs()(p_fc in arb_posterior(), p_bp in arb_posterior(), gives in any::<bool>(),
                    r in arb_move(), risk in proptest::array::uniform4(0.0f32..1.0),
                    intent in arb_move()) -> StepInputs {
        let h = HumanOutput { a_fc: Move::argmax(&p_fc), a_bp: Move::argmax(&p_bp), p_fc, p_bp, gives_input: gives, intent };
        StepInputs { human: Some(h), td3: Some(td3(r)), blocker: Some(BlockerOutput::from_risk(risk, 0.5)) }
    }
}

proptest! {
    #[test]
    fn a_blocker_that_flags_nothing_makes_fb_equal_nb(mut inp in arb_inputs()) {
        inp.blocker = Some(BlockerOutput::none());
        let cfg = TreeConfig::default();
        prop_assert_eq!(decide(Scheme::CoFb, &cfg, &inp), decide(Scheme::CoNb, &cfg, &inp));
        prop_assert_eq!(decide(Scheme::CoPpb, &cfg, &inp), decide(Scheme::CoNb, &cfg, &inp));
        let fb = decide(Scheme::EegFb, &cfg, &inp);
        let nb = decide(Scheme::EegNb, &cfg, &inp);
        prop_assert_eq!(fb, nb);
    }

    #[test]
    fn fb_schemes_never_execute_a_flagged_human_action(inp in arb_inputs(), cfg_safe in any::<bool>()) {
        let cfg = TreeConfig {
            veto_replacement: if cfg_safe { VetoReplacement::Td3ThenSafest } else { VetoReplacement::Td3 },
            ..TreeConfig::default()
        };
        let b = inp.blocker.unwrap();
        for s in [Scheme::EegFb, Scheme::CoFb] {
            let d = decide(s, &cfg, &inp);
            if matches!(d.authority, Authority::Human | Authority::Shared) {
                let m = d.executed.unwrap();
                prop_assert!(!b.is_risky(m), "{} executed flagged {}", s, m);
            }
            if d.vetoed { prop_assert!(d.authority != Authority::Human); }
        }
    }

    #[test]
    fn a_fully_risky_action_set_never_executes_a_human_action_under_fb(mut inp in arb_inputs()) {
        inp.blocker = Some(BlockerOutput::from_risk([1.0; 4], 0.5));
        for s in [Scheme::EegFb, Scheme::CoFb] {
            let d = decide(s, &TreeConfig::default(), &inp);
            prop_assert!(d.vetoed);
            prop_assert_eq!(d.authority, Authority::Td3);
            prop_assert_eq!(d.executed, inp.td3.map(|t| t.action));
        }
    }

    #[test]
    fn decisions_are_total_and_consistent(inp in arb_inputs(), drop in 0u8..8, scheme in 0u8..8) {
        let mut inp = inp;
        if drop & 1 != 0 { inp.human = None; }
        if drop & 2 != 0 { inp.td3 = None; }
        if drop & 4 != 0 { inp.blocker = None; }
        let s = Scheme::from_code(scheme).unwrap();
        for cfg in [TreeConfig::default(), TreeConfig { blocker_missing: BlockerMissing::Unguarded, ..TreeConfig::default() }] {
            let d = decide(s, &cfg, &inp);
            prop_assert_eq!(d.executed.is_none(), d.layer == Layer::Halt);
            if d.executed.is_none() { prop_assert_eq!(d.authority, Authority::None); }
            if d.unguarded { prop_assert!(inp.blocker.is_none()); }
            if d.vetoed { prop_assert!(inp.blocker.is_some()); }
            // Never read the intent: changing it changes nothing.
            let mut other = inp;
            if let Some(h) = other.human.as_mut() { h.intent = Move::ALL[(h.intent.index() + 1) % 4]; }
            prop_assert_eq!(decide(s, &cfg, &other), d);
        }
    }

    #[test]
    fn td3_only_never_depends_on_the_human(a in arb_inputs(), b in arb_inputs()) {
        let mut b = b;
        b.td3 = a.td3;
        b.blocker = a.blocker;
        prop_assert_eq!(decide(Scheme::Td3, &TreeConfig::default(), &a), decide(Scheme::Td3, &TreeConfig::default(), &b));
    }
}
