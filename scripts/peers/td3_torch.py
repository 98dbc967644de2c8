#!/usr/bin/env python3
"""Reference TD3 of the project in PyTorch: the straightforward port a Python user would write.

scripts/bench_td3.sh runs it next to the Rust TD3 (agents/td3) and reports the ratio of their
gradient updates per second on one core.

The algorithm is TD3 as published by its authors (Fujimoto et al. 2018, github.com/sfujim/TD3,
TD3.py / utils.py / main.py) with its default hyper-parameters:
  twin critics Q1, Q2 and a deterministic tanh actor, each with its own target copy;
  critic target y = r + not_done * discount * min(Q1', Q2')(s', a'), with target policy smoothing
  a' = clip(actor'(s') + clip(N(0, policy_noise), -noise_clip, noise_clip), -1, 1);
  loss MSE(Q1, y) + MSE(Q2, y); actor loss -Q1(s, actor(s)) and Polyak target updates every
  policy_freq-th critic step;
  discount 0.99, tau 0.005, policy_noise 0.2, noise_clip 0.5, policy_freq 2, Adam lr 3e-4 for the
  actor and the critics, batch 256, replay buffer of 1e6 sampled uniformly with replacement,
  Gaussian exploration noise of std 0.1 on the actor's output.
The one change is the size of the networks: the paper's (Phang & Hirata) hidden layers 16 and 8
instead of 256 and 256, for the actor and for each critic.

The environment is the project's 16x16 grid (the rules of agents/env/src/grid.rs): the player
spawns at (8, 8), one visible target on a random free cell; moves left, right, up (y - 1), down
(y + 1); reward +1 for reaching the visible target (which then moves to a new free cell), +0.5 for
a move that brings the player closer to it, -0.5 for a move away, -10 for a move across the
boundary (a fail: terminal for TD3, the episode restarts at the spawn cell with a new target).
--env invisible adds the invisible target: while there is none, one appears on a random free cell
with probability 0.01 per step (not on the step that collected the last one); reaching it gives
+10. TD3 observes (player x, player y, target x, target y) / 15, never the invisible target.

The actor's output becomes a move by --mapping:
  argmax4  4-D proto-action, one entry per move (left, right, up, down); the move is its argmax.
           The replay buffer stores the (noisy) proto-action, so the critics learn Q(s, proto).
  dir2     2-D (ax, ay); scores (-ax, ax, -ay, ay), the move is their argmax.

Modes (the last line printed is always one JSON object):
  bench  fill the buffer with 10 000 uniformly random transitions, do 200 warm-up updates, then
         time --updates gradient updates (each one critic step; every 2nd also the actor step and
         the target updates). Keys: updates, seconds, updates_per_s, torch, ...
  loop   --start uniformly random steps, then --steps timed steps of actor + exploration noise,
         environment step and one update each. Keys: env_steps, seconds, steps_per_s, ...
  learn  as loop, then a greedy evaluation of --eval-steps steps in each variant: visible and
         invisible targets reached, fails, closer moves, reward, and the shortest-path oracle's
         targets in the same world for scale.

Run on one thread for the benchmark: OPENBLAS_NUM_THREADS=1 OMP_NUM_THREADS=1 ... --threads 1.
Pinned versions: scripts/requirements-td3.txt.
"""
import argparse
import copy
import json
import time

import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F

# --------------------------------------------------------------------------- environment
# (dx, dy) per move, in the project's order: left, right, up, down (up decreases y).
MOVES = ((-1, 0), (1, 0), (0, -1), (0, 1))


class Grid:
    """The project's grid world; all its randomness comes from its own generator."""

    def __init__(self, invisible=False, size=16, p_invisible=0.01, seed=0):
        self.size = size
        self.with_invisible = invisible
        self.p_invisible = p_invisible
        self.rng = np.random.default_rng(seed)
        self.spawn = (size // 2, size // 2)
        self.player = self.spawn
        self.target = None
        self.hidden = None  # the invisible target's cell, when there is one
        self.restart()

    def _free_cell(self):
        while True:
            c = (int(self.rng.integers(self.size)), int(self.rng.integers(self.size)))
            if c != self.player and c != self.target and c != self.hidden:
                return c

    def restart(self):
        """New episode: player at the spawn cell, a new visible target, no invisible one."""
        self.player = self.spawn
        self.target = None
        self.hidden = None
        self.target = self._free_cell()

    def observe(self):
        s = float(self.size - 1)
        return np.array([self.player[0] / s, self.player[1] / s,
                         self.target[0] / s, self.target[1] / s], dtype=np.float32)

    def step(self, move):
        """Apply move 0..3; returns (reward, fail, event dict)."""
        ev = {"visible": 0, "invisible": 0, "fail": 0, "closer": 0}
        dx, dy = MOVES[move]
        nx, ny = self.player[0] + dx, self.player[1] + dy
        if not (0 <= nx < self.size and 0 <= ny < self.size):
            ev["fail"] = 1
            self.restart()
            return -10.0, True, ev
        tx, ty = self.target
        before = abs(self.player[0] - tx) + abs(self.player[1] - ty)
        after = abs(nx - tx) + abs(ny - ty)
        self.player = (nx, ny)
        reward = 0.0
        if self.player == self.hidden:
            ev["invisible"] = 1
            reward += 10.0
            self.hidden = None
        if self.player == self.target:
            ev["visible"] = 1
            ev["closer"] = 1
            reward += 1.0
            self.target = self._free_cell()
        elif after < before:
            ev["closer"] = 1
            reward += 0.5
        elif after > before:
            reward -= 0.5
        if (self.with_invisible and self.hidden is None and not ev["invisible"]
                and self.rng.random() < self.p_invisible):
            self.hidden = self._free_cell()
        return reward, False, ev

    def oracle_move(self):
        """Shortest-path move towards the visible target (x first, then y)."""
        dx = self.target[0] - self.player[0]
        dy = self.target[1] - self.player[1]
        if dx != 0:
            return 1 if dx > 0 else 0
        return 3 if dy > 0 else 2


def to_move(mapping, a):
    scores = a if mapping == "argmax4" else np.array([-a[0], a[0], -a[1], a[1]])
    return int(np.argmax(scores))  # first entry on ties


# --------------------------------------------------------------------------- replay buffer
class Replay:
    """Ring buffer of (s, a, s', r, not_done), sampled uniformly with replacement."""

    def __init__(self, s_dim, a_dim, capacity=1_000_000):
        self.capacity = capacity
        self.next = 0
        self.size = 0
        self.s = np.zeros((capacity, s_dim), dtype=np.float32)
        self.a = np.zeros((capacity, a_dim), dtype=np.float32)
        self.s2 = np.zeros((capacity, s_dim), dtype=np.float32)
        self.r = np.zeros((capacity, 1), dtype=np.float32)
        self.not_done = np.zeros((capacity, 1), dtype=np.float32)

    def push(self, s, a, s2, r, done):
        i = self.next
        self.s[i] = s
        self.a[i] = a
        self.s2[i] = s2
        self.r[i] = r
        self.not_done[i] = 0.0 if done else 1.0
        self.next = (i + 1) % self.capacity
        self.size = min(self.size + 1, self.capacity)

    def sample(self, n):
        idx = np.random.randint(0, self.size, size=n)
        return tuple(torch.from_numpy(arr[idx])
                     for arr in (self.s, self.a, self.s2, self.r, self.not_done))


# --------------------------------------------------------------------------- networks
class Actor(nn.Module):
    def __init__(self, s_dim, a_dim, h1, h2):
        super().__init__()
        self.body = nn.Sequential(nn.Linear(s_dim, h1), nn.ReLU(),
                                  nn.Linear(h1, h2), nn.ReLU(),
                                  nn.Linear(h2, a_dim), nn.Tanh())

    def forward(self, s):
        return self.body(s)


def q_head(in_dim, h1, h2):
    return nn.Sequential(nn.Linear(in_dim, h1), nn.ReLU(), nn.Linear(h1, h2), nn.ReLU(),
                         nn.Linear(h2, 1))


class TwinCritic(nn.Module):
    def __init__(self, s_dim, a_dim, h1, h2):
        super().__init__()
        self.q1 = q_head(s_dim + a_dim, h1, h2)
        self.q2 = q_head(s_dim + a_dim, h1, h2)

    def forward(self, s, a):
        sa = torch.cat((s, a), dim=1)
        return self.q1(sa), self.q2(sa)

    def first(self, s, a):
        return self.q1(torch.cat((s, a), dim=1))


# --------------------------------------------------------------------------- TD3
class TD3:
    def __init__(self, s_dim, a_dim, h1=16, h2=8, lr=3e-4, discount=0.99, tau=0.005,
                 policy_noise=0.2, noise_clip=0.5, policy_freq=2):
        self.actor = Actor(s_dim, a_dim, h1, h2)
        self.actor_target = copy.deepcopy(self.actor)
        self.actor_opt = torch.optim.Adam(self.actor.parameters(), lr=lr)
        self.critic = TwinCritic(s_dim, a_dim, h1, h2)
        self.critic_target = copy.deepcopy(self.critic)
        self.critic_opt = torch.optim.Adam(self.critic.parameters(), lr=lr)
        self.discount = discount
        self.tau = tau
        self.policy_noise = policy_noise
        self.noise_clip = noise_clip
        self.policy_freq = policy_freq
        self.iterations = 0

    @torch.no_grad()
    def act(self, s):
        return self.actor(torch.from_numpy(s).unsqueeze(0))[0].numpy()

    def _soft_update(self, net, target):
        with torch.no_grad():
            for p, tp in zip(net.parameters(), target.parameters()):
                tp.mul_(1.0 - self.tau).add_(p, alpha=self.tau)

    def update(self, buf, batch):
        """One gradient update: a critic step, and every policy_freq-th an actor step."""
        self.iterations += 1
        s, a, s2, r, not_done = buf.sample(batch)
        with torch.no_grad():
            smooth = (torch.randn_like(a) * self.policy_noise).clamp(-self.noise_clip, self.noise_clip)
            a2 = (self.actor_target(s2) + smooth).clamp(-1.0, 1.0)
            t1, t2 = self.critic_target(s2, a2)
            y = r + not_done * self.discount * torch.min(t1, t2)
        q1, q2 = self.critic(s, a)
        critic_loss = F.mse_loss(q1, y) + F.mse_loss(q2, y)
        self.critic_opt.zero_grad()
        critic_loss.backward()
        self.critic_opt.step()
        if self.iterations % self.policy_freq == 0:
            actor_loss = -self.critic.first(s, self.actor(s)).mean()
            self.actor_opt.zero_grad()
            actor_loss.backward()
            self.actor_opt.step()
            self._soft_update(self.critic, self.critic_target)
            self._soft_update(self.actor, self.actor_target)


# --------------------------------------------------------------------------- runs
def random_steps(env, buf, a_dim, mapping, n, max_ep):
    """n transitions of uniformly random proto-actions in [-1, 1]."""
    s, ep_len = env.observe(), 0
    for _ in range(n):
        a = np.random.uniform(-1.0, 1.0, size=a_dim).astype(np.float32)
        r, fail, _ = env.step(to_move(mapping, a))
        s2 = env.observe()
        buf.push(s, a, s2, r, fail)
        s, ep_len = s2, 0 if fail else ep_len + 1
        if max_ep and ep_len >= max_ep:  # time limit: the stored transition still bootstraps
            env.restart()
            s, ep_len = env.observe(), 0


def train_steps(agent, env, buf, args, a_dim):
    """args.steps steps of noisy actor + environment step + one update; returns counters."""
    tally = {"train_fails": 0, "train_visible": 0, "train_invisible": 0, "episodes": 0}
    s, ep_len = env.observe(), 0
    for _ in range(args.steps):
        a = agent.act(s) + np.random.normal(0.0, args.expl, size=a_dim)
        a = np.clip(a, -1.0, 1.0).astype(np.float32)
        r, fail, ev = env.step(to_move(args.mapping, a))
        s2 = env.observe()
        buf.push(s, a, s2, r, fail)
        agent.update(buf, args.batch)
        tally["train_fails"] += ev["fail"]
        tally["train_visible"] += ev["visible"]
        tally["train_invisible"] += ev["invisible"]
        s, ep_len = s2, ep_len + 1
        if fail or (args.max_ep and ep_len >= args.max_ep):
            if not fail:
                env.restart()
                s = env.observe()
            tally["episodes"] += 1
            ep_len = 0
    return tally


def evaluate(policy, invisible, steps, seed):
    """Greedy run of `steps` steps in a fresh world; policy(env) -> move."""
    env = Grid(invisible=invisible, seed=seed)
    out = {"visible": 0, "invisible": 0, "fail": 0, "closer": 0, "reward": 0.0}
    for _ in range(steps):
        r, _, ev = env.step(policy(env))
        out["reward"] += r
        for k in ("visible", "invisible", "fail", "closer"):
            out[k] += ev[k]
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--mode", choices=("bench", "loop", "learn"), default="bench")
    ap.add_argument("--mapping", choices=("argmax4", "dir2"), default="argmax4")
    ap.add_argument("--env", choices=("visible", "invisible"), default="visible",
                    help="training world of loop/learn")
    ap.add_argument("--threads", type=int, default=1, help="torch intra-op threads")
    ap.add_argument("--updates", type=int, default=5000, help="timed updates (bench)")
    ap.add_argument("--steps", type=int, default=20000, help="timed environment steps (loop, learn)")
    ap.add_argument("--start", type=int, default=10000,
                    help="uniformly random steps before learning (loop, learn)")
    ap.add_argument("--batch", type=int, default=256)
    ap.add_argument("--expl", type=float, default=0.1, help="std of the exploration noise")
    ap.add_argument("--lr", type=float, default=3e-4, help="Adam learning rate, actor and critics")
    ap.add_argument("--discount", type=float, default=0.99)
    ap.add_argument("--tau", type=float, default=0.005)
    ap.add_argument("--policy-noise", type=float, default=0.2)
    ap.add_argument("--noise-clip", type=float, default=0.5)
    ap.add_argument("--policy-freq", type=int, default=2)
    ap.add_argument("--h1", type=int, default=16)
    ap.add_argument("--h2", type=int, default=8)
    ap.add_argument("--max-ep", type=int, default=1000,
                    help="time limit of a training episode in steps (0: only a fail ends one)")
    ap.add_argument("--eval-steps", type=int, default=1000)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()

    torch.set_num_threads(args.threads)
    try:
        torch.set_num_interop_threads(args.threads)
    except RuntimeError:  # only allowed before any parallel work; harmless to skip
        pass
    torch.manual_seed(args.seed)
    np.random.seed(args.seed)  # replay sampling and exploration noise (as in sfujim/TD3)

    s_dim, a_dim = 4, (4 if args.mapping == "argmax4" else 2)
    agent = TD3(s_dim, a_dim, args.h1, args.h2, lr=args.lr, discount=args.discount, tau=args.tau,
                policy_noise=args.policy_noise, noise_clip=args.noise_clip,
                policy_freq=args.policy_freq)
    buf = Replay(s_dim, a_dim)
    res = {"impl": "scripts/peers/td3_torch.py (PyTorch)", "mode": args.mode,
           "mapping": args.mapping, "threads": args.threads, "batch": args.batch,
           "hidden": [args.h1, args.h2], "policy_delay": args.policy_freq, "lr": args.lr,
           "discount": args.discount, "tau": args.tau, "torch": torch.__version__,
           "numpy": np.__version__}

    if args.mode == "bench":
        random_steps(Grid(seed=args.seed), buf, a_dim, args.mapping, 10_000, args.max_ep)
        for _ in range(200):
            agent.update(buf, args.batch)
        t0 = time.perf_counter()
        for _ in range(args.updates):
            agent.update(buf, args.batch)
        dt = time.perf_counter() - t0
        res.update(updates=args.updates, seconds=round(dt, 3),
                   updates_per_s=round(args.updates / dt, 1))
    else:
        env = Grid(invisible=args.env == "invisible", seed=args.seed)
        random_steps(env, buf, a_dim, args.mapping, args.start, args.max_ep)
        env.restart()
        t0 = time.perf_counter()
        tally = train_steps(agent, env, buf, args, a_dim)
        dt = time.perf_counter() - t0
        res.update(env=args.env, start=args.start, expl=args.expl, env_steps=args.steps,
                   updates=agent.iterations, seconds=round(dt, 3),
                   steps_per_s=round(args.steps / dt, 1), **tally)
        if args.mode == "learn":
            greedy = lambda e: to_move(args.mapping, agent.act(e.observe()))
            oracle = lambda e: e.oracle_move()
            for name, inv in (("visible", False), ("invisible", True)):
                seed = 1000 + args.seed
                res[f"eval_{name}"] = evaluate(greedy, inv, args.eval_steps, seed)
                res[f"eval_{name}"]["oracle_visible"] = evaluate(oracle, inv, args.eval_steps, seed)["visible"]
    print(json.dumps(res))


if __name__ == "__main__":
    main()
