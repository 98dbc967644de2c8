//! Trained policies in the TD3 role, as [`MachineAgent`]s.

use crate::config::{ActionMapping, StateEncoding};
use crate::weights::{DqnWeights, Td3Weights};
use copilot_nn::{Mlp, Workspace};
use copilot_protocol::agent::{MachineAgent, MachineOutput};
use copilot_protocol::geometry::{Move, Observation};

/// The greedy TD3 actor: the move is the mapping of its proto-action.
#[derive(Debug, Clone)]
pub struct Td3Policy {
    actor: Mlp,
    mapping: ActionMapping,
    state: StateEncoding,
    ws: Workspace,
}

impl Td3Policy {
    pub fn new(w: Td3Weights) -> Td3Policy {
        Td3Policy::from_mlp(w.actor, w.config.mapping, w.config.state)
    }

    pub fn from_mlp(actor: Mlp, mapping: ActionMapping, state: StateEncoding) -> Td3Policy {
        let ws = Workspace::new(&actor, 1);
        Td3Policy {
            actor,
            mapping,
            state,
            ws,
        }
    }

    /// The raw actor output for an observation.
    pub fn proto(&mut self, obs: &Observation) -> Vec<f32> {
        self.ws
            .input_mut()
            .as_mut_slice()
            .copy_from_slice(&self.state.encode(obs));
        self.actor.forward(&mut self.ws);
        self.ws.output().as_slice().to_vec()
    }
}

impl MachineAgent for Td3Policy {
    fn act(&mut self, obs: &Observation) -> MachineOutput {
        self.ws
            .input_mut()
            .as_mut_slice()
            .copy_from_slice(&self.state.encode(obs));
        self.actor.forward(&mut self.ws);
        let mut proto = [0.0; 4];
        self.mapping.scores(self.ws.output().as_slice(), &mut proto);
        MachineOutput {
            action: Move::argmax(&proto),
            proto,
        }
    }
    fn name(&self) -> &str {
        "td3"
    }
}

/// The greedy Double-DQN control: the move is the argmax of its Q-values, which it reports as
/// its proto-action.
#[derive(Debug, Clone)]
pub struct DqnPolicy {
    q: Mlp,
    ws: Workspace,
}

impl DqnPolicy {
    pub fn new(w: DqnWeights) -> DqnPolicy {
        DqnPolicy::from_mlp(w.q)
    }

    pub fn from_mlp(q: Mlp) -> DqnPolicy {
        let ws = Workspace::new(&q, 1);
        DqnPolicy { q, ws }
    }

    /// The four Q-values of an observation.
    pub fn q_values(&mut self, obs: &Observation) -> [f32; 4] {
        self.ws
            .input_mut()
            .as_mut_slice()
            .copy_from_slice(&obs.features());
        self.q.forward(&mut self.ws);
        let mut q = [0.0; 4];
        q.copy_from_slice(self.ws.output().as_slice());
        q
    }
}

impl MachineAgent for DqnPolicy {
    fn act(&mut self, obs: &Observation) -> MachineOutput {
        let proto = self.q_values(obs);
        MachineOutput {
            action: Move::argmax(&proto),
            proto,
        }
    }
    fn name(&self) -> &str {
        "dqn"
    }
}
