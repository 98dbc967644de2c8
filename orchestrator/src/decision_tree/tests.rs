use super::*;

#[test]
fn td3_scheme_executes_a_r() {
    let h = HumanOutput {
        a_fc: Move::Left,
        a_bp: Move::Left,
        p_fc: [0.7, 0.1, 0.1, 0.1],
        p_bp: [0.7, 0.1, 0.1, 0.1],
        gives_input: true,
        intent: Move::Left,
    };
    let inp = StepInputs {
        human: Some(h),
        td3: Some(MachineOutput {
            action: Move::Up,
            proto: [0.0, 0.0, 1.0, 0.0],
        }),
        blocker: Some(BlockerOutput::none()),
    };
    let d = decide(Scheme::Td3, &TreeConfig::default(), &inp);
    assert_eq!(d.executed, Some(Move::Up));
    assert_eq!(d.authority, Authority::Td3);
}
