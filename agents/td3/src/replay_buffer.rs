//! A fixed-capacity ring buffer of transitions, stored as flat arrays so a sampled batch is a
//! few slice copies into the networks' column-major input matrices.

use copilot_protocol::seed::ChaCha8Rng;
use nalgebra::DMatrix;
use rand::Rng;

pub const STATE_DIM: usize = 4;

#[derive(Debug, Clone)]
pub struct ReplayBuffer {
    cap: usize,
    a_dim: usize,
    len: usize,
    next: usize,
    s: Vec<f32>,
    a: Vec<f32>,
    r: Vec<f32>,
    s2: Vec<f32>,
    not_done: Vec<f32>,
}

/// One sampled batch, laid out for the networks (`batch x features`).
#[derive(Debug, Clone)]
pub struct Batch {
    pub s: DMatrix<f32>,
    pub a: DMatrix<f32>,
    pub s2: DMatrix<f32>,
    pub r: Vec<f32>,
    pub not_done: Vec<f32>,
}

impl Batch {
    pub fn new(a_dim: usize, n: usize) -> Batch {
        Batch {
            s: DMatrix::zeros(n, STATE_DIM),
            a: DMatrix::zeros(n, a_dim),
            s2: DMatrix::zeros(n, STATE_DIM),
            r: vec![0.0; n],
            not_done: vec![0.0; n],
        }
    }
}

impl ReplayBuffer {
    /// Storage grows as transitions arrive, so a large configured capacity costs no memory a
    /// short run never fills.
    pub fn new(capacity: usize, a_dim: usize) -> ReplayBuffer {
        ReplayBuffer {
            cap: capacity.max(1),
            a_dim,
            len: 0,
            next: 0,
            s: Vec::new(),
            a: Vec::new(),
            r: Vec::new(),
            s2: Vec::new(),
            not_done: Vec::new(),
        }
    }

    pub fn len(&self) -> usize {
        self.len
    }

    pub fn push(&mut self, s: &[f32; 4], a: &[f32], r: f32, s2: &[f32; 4], done: bool) {
        let nd = if done { 0.0 } else { 1.0 };
        if self.len < self.cap {
            self.s.extend_from_slice(s);
            self.a.extend_from_slice(&a[..self.a_dim]);
            self.r.push(r);
            self.s2.extend_from_slice(s2);
            self.not_done.push(nd);
            self.len += 1;
        } else {
            let i = self.next;
            self.s[i * 4..i * 4 + 4].copy_from_slice(s);
            self.a[i * self.a_dim..(i + 1) * self.a_dim].copy_from_slice(&a[..self.a_dim]);
            self.r[i] = r;
            self.s2[i * 4..i * 4 + 4].copy_from_slice(s2);
            self.not_done[i] = nd;
        }
        self.next = (self.next + 1) % self.cap;
    }

    /// Fill `b` with uniformly drawn transitions (with replacement). The buffer must not be
    /// empty.
    pub fn sample(&self, rng: &mut ChaCha8Rng, b: &mut Batch) {
        let n = b.r.len();
        let ad = self.a_dim;
        let (bs, ba, bs2) = (b.s.as_mut_slice(), b.a.as_mut_slice(), b.s2.as_mut_slice());
        for j in 0..n {
            let i = rng.random_range(0..self.len);
            for k in 0..STATE_DIM {
                bs[k * n + j] = self.s[i * STATE_DIM + k];
                bs2[k * n + j] = self.s2[i * STATE_DIM + k];
            }
            for k in 0..ad {
                ba[k * n + j] = self.a[i * ad + k];
            }
            b.r[j] = self.r[i];
            b.not_done[j] = self.not_done[i];
        }
    }
}

/// A standard normal draw (Box-Muller; one of the pair is discarded to keep the stream simple).
pub fn normal(rng: &mut ChaCha8Rng) -> f32 {
    let u1: f32 = rng.random_range(f32::EPSILON..1.0);
    let u2: f32 = rng.random();
    (-2.0 * u1.ln()).sqrt() * (std::f32::consts::TAU * u2).cos()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ring_overwrites_the_oldest_and_samples_what_was_stored() {
        let mut r = ReplayBuffer::new(3, 2);
        for k in 0..5 {
            let v = k as f32;
            r.push(&[v; 4], &[v, -v], v, &[v + 1.0; 4], k == 4);
        }
        assert_eq!(r.len(), 3);
        let rewards: Vec<f32> = r.r.clone();
        assert_eq!(rewards, vec![3.0, 4.0, 2.0]);
        let mut b = Batch::new(2, 50);
        r.sample(&mut copilot_protocol::seed::rng(1), &mut b);
        for j in 0..50 {
            let v = b.r[j];
            assert!((2.0..=4.0).contains(&v));
            assert_eq!(b.s[(j, 0)], v);
            assert_eq!(b.a[(j, 1)], -v);
            assert_eq!(b.s2[(j, 3)], v + 1.0);
            assert_eq!(b.not_done[j], if v == 4.0 { 0.0 } else { 1.0 });
        }
    }

    #[test]
    fn normal_draws_have_unit_variance() {
        let mut rng = copilot_protocol::seed::rng(3);
        let n = 20_000;
        let xs: Vec<f32> = (0..n).map(|_| normal(&mut rng)).collect();
        let mean = xs.iter().sum::<f32>() / n as f32;
        let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f32>() / n as f32;
        assert!(
            mean.abs() < 0.03 && (var - 1.0).abs() < 0.05,
            "{mean} {var}"
        );
    }
}
