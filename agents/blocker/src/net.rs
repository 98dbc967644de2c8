//! The blocker as a [`BlockerAgent`]: one batched forward pass over the four moves.

use crate::weights::BlockerWeights;
use copilot_nn::{Mlp, Workspace};
use copilot_protocol::agent::{BlockerAgent, BlockerOutput};
use copilot_protocol::geometry::{Move, Observation};

/// Network input of `(obs, m)`: the normalised state followed by the one-hot move.
pub fn input(obs: &Observation, m: Move, out: &mut [f32]) {
    out[..4].copy_from_slice(&obs.features());
    out[4..8].fill(0.0);
    out[4 + m.index()] = 1.0;
}

#[derive(Debug, Clone)]
pub struct BlockerNet {
    net: Mlp,
    threshold: f32,
    ws: Workspace,
}

impl BlockerNet {
    pub fn new(w: BlockerWeights) -> BlockerNet {
        BlockerNet::from_mlp(w.net, w.threshold)
    }

    pub fn from_mlp(net: Mlp, threshold: f32) -> BlockerNet {
        let ws = Workspace::new(&net, 4);
        BlockerNet { net, threshold, ws }
    }

    pub fn threshold(&self) -> f32 {
        self.threshold
    }

    /// Predicted failure risk of each move, indexed by [`Move::index`].
    pub fn risk(&mut self, obs: &Observation) -> [f32; 4] {
        let mut v = [0.0; 8];
        let x = self.ws.input_mut();
        for m in Move::ALL {
            input(obs, m, &mut v);
            for (c, &val) in v.iter().enumerate() {
                x[(m.index(), c)] = val;
            }
        }
        self.net.forward(&mut self.ws);
        let mut r = [0.0; 4];
        r.copy_from_slice(self.ws.output().as_slice());
        r
    }
}

impl BlockerAgent for BlockerNet {
    fn assess(&mut self, obs: &Observation) -> BlockerOutput {
        // The net regresses the failure indicator, so its raw output strays slightly outside
        // [0, 1]; the frame carries a probability-range risk (the veto is unchanged because
        // the threshold lies inside the range).
        let r = self.risk(obs).map(|v| v.clamp(0.0, 1.0));
        BlockerOutput::from_risk(r, self.threshold)
    }
    fn name(&self) -> &str {
        "blocker"
    }
}
