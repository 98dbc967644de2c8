//! What one step of the environment did ([`StepInfo`]), its one encoding into the frames'
//! `events` bits, and the one function that turns a step into the two frames the environment
//! publishes ([`step_frames`]): every transport (iceoryx2, the UDS baseline, the conformance
//! suite) builds its frames here, so the observation never carries what the machine must not
//! see.

use crate::frames::{events, ObservationFrame, StateFrame};
use crate::geometry::FullState;
use serde::{Deserialize, Serialize};

/// What one step did: everything the metrics and the training reward need.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct StepInfo {
    pub reward: f32,
    /// The move reduced the Manhattan distance to the visible target (a move onto it counts).
    pub closer: bool,
    /// The move increased it.
    pub away: bool,
    pub visible_hit: bool,
    pub invisible_hit: bool,
    /// The move crossed the boundary: the episode ended and the player is back at the spawn cell.
    pub fail: bool,
    /// An invisible target appeared at the end of this step.
    pub invisible_spawned: bool,
}

impl StepInfo {
    /// The episode ended with this step (only a fail ends an episode).
    pub fn terminal(&self) -> bool {
        self.fail
    }

    /// The `events` bits of a frame (docs/PROTOCOL.md, "Events").
    pub fn events(&self) -> u32 {
        let mut e = 0;
        for (on, bit) in [
            (self.closer, events::CLOSER),
            (self.away, events::AWAY),
            (self.visible_hit, events::VISIBLE_HIT),
            (self.invisible_hit, events::INVISIBLE_HIT),
            (self.fail, events::FAIL),
            (self.invisible_spawned, events::INVISIBLE_SPAWNED),
        ] {
            if on {
                e |= bit;
            }
        }
        e
    }

    /// The step a frame's reward and `events` bits describe (bits outside [`events::ALL`] are
    /// ignored).
    pub fn from_events(reward: f32, e: u32) -> StepInfo {
        StepInfo {
            reward,
            closer: e & events::CLOSER != 0,
            away: e & events::AWAY != 0,
            visible_hit: e & events::VISIBLE_HIT != 0,
            invisible_hit: e & events::INVISIBLE_HIT != 0,
            fail: e & events::FAIL != 0,
            invisible_spawned: e & events::INVISIBLE_SPAWNED != 0,
        }
    }

    /// The reward the machine may see: without the bonus of an invisible hit, which would
    /// reveal the invisible target (`invisible_reward` is the environment's bonus).
    pub fn visible_reward(&self, invisible_reward: f32) -> f32 {
        if self.invisible_hit {
            self.reward - invisible_reward
        } else {
            self.reward
        }
    }
}

/// The state frame (env -> human, orchestrator) and the observation frame (env -> TD3,
/// blocker) of step `step`, reached by the move that `info` describes. The observation drops
/// the invisible target, its events and its reward bonus (`invisible_reward`).
pub fn step_frames(
    run_id: u64,
    step: u64,
    full: &FullState,
    info: &StepInfo,
    invisible_reward: f32,
    episode: u64,
) -> (StateFrame, ObservationFrame) {
    let e = info.events();
    let state = StateFrame::new(run_id, step, full, info.reward, e, episode);
    let obs = ObservationFrame::new(
        run_id,
        step,
        &full.obs,
        info.visible_reward(invisible_reward),
        e,
        episode,
    );
    (state, obs)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::{Observation, Pos};
    use proptest::prelude::*;

    proptest! {
        #[test]
        fn events_round_trip(bits in 0u32..64, reward in -20.0f32..20.0) {
            let i = StepInfo::from_events(reward, bits);
            prop_assert_eq!(i.events(), bits);
            prop_assert_eq!(StepInfo::from_events(reward, i.events()), i);
        }
    }

    #[test]
    fn the_observation_hides_the_invisible_target() {
        let full = FullState {
            obs: Observation {
                player: Pos::new(1, 2),
                target: Pos::new(3, 4),
                size: 16,
            },
            invisible: Some(Pos::new(5, 6)),
        };
        let info = StepInfo {
            reward: 10.5,
            closer: true,
            invisible_hit: true,
            invisible_spawned: true,
            ..StepInfo::default()
        };
        let (s, o) = step_frames(1, 9, &full, &info, 10.0, 2);
        assert_eq!(s.reward, 10.5);
        assert_eq!(s.events, info.events());
        assert_eq!(o.reward, 0.5);
        assert_eq!(o.events, events::CLOSER);
        assert_eq!(s.full_state(1), Ok(full));
        assert_eq!(o.observation(1), Ok(full.obs));
    }
}
