//! Every rule of the grid, with the paper's values as defaults (see docs/DESIGN.md).

use serde::{Deserialize, Serialize};
use thiserror::Error;

/// With or without invisible targets.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum EnvVariant {
    Visible,
    Invisible,
}

impl EnvVariant {
    pub fn name(self) -> &'static str {
        match self {
            EnvVariant::Visible => "visible",
            EnvVariant::Invisible => "invisible",
        }
    }
}

impl std::str::FromStr for EnvVariant {
    type Err = ConfigError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "visible" => Ok(EnvVariant::Visible),
            "invisible" => Ok(EnvVariant::Invisible),
            other => Err(ConfigError::Invalid(format!(
                "unknown environment variant '{other}': expected 'visible' or 'invisible'"
            ))),
        }
    }
}

#[derive(Debug, Error, PartialEq)]
pub enum ConfigError {
    #[error("invalid environment configuration: {0}")]
    Invalid(String),
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EnvConfig {
    pub variant: EnvVariant,
    /// Side length of the square grid (the paper: 16).
    pub size: i32,
    /// Spawn cell of every episode; default `(size/2, size/2)`, i.e. (8, 8) on 16x16.
    pub spawn: Option<(i32, i32)>,
    /// Reward and score for reaching the visible target.
    pub visible_reward: f32,
    /// Reward and score for reaching the invisible target.
    pub invisible_reward: f32,
    /// Probability per step that an invisible target appears while none exists.
    pub invisible_prob: f64,
    /// Shaping reward for a move that reduces the Manhattan distance to the visible target.
    pub closer_reward: f32,
    /// Shaping reward for a move that increases it (negative).
    pub away_reward: f32,
    /// Whether the move onto the visible target also earns `closer_reward` on top of
    /// `visible_reward` (default: no, it earns `visible_reward` alone).
    pub shaping_on_hit: bool,
    /// Reward for a move across the boundary (also a fail that ends the episode).
    pub wall_reward: f32,
}

impl Default for EnvConfig {
    fn default() -> Self {
        EnvConfig {
            variant: EnvVariant::Visible,
            size: 16,
            spawn: None,
            visible_reward: 1.0,
            invisible_reward: 10.0,
            invisible_prob: 0.01,
            closer_reward: 0.5,
            away_reward: -0.5,
            shaping_on_hit: false,
            wall_reward: -10.0,
        }
    }
}

impl EnvConfig {
    pub fn new(variant: EnvVariant) -> EnvConfig {
        EnvConfig {
            variant,
            ..EnvConfig::default()
        }
    }

    pub fn spawn_cell(&self) -> (i32, i32) {
        self.spawn.unwrap_or((self.size / 2, self.size / 2))
    }

    pub fn validate(&self) -> Result<(), ConfigError> {
        // The frames' rule: a size they would refuse cannot be configured.
        let sizes = copilot_protocol::validate::GRID_SIZES;
        if !sizes.contains(&self.size) {
            return Err(ConfigError::Invalid(format!(
                "size {} must be in {}..={}",
                self.size,
                sizes.start(),
                sizes.end()
            )));
        }
        let (sx, sy) = self.spawn_cell();
        if !(0..self.size).contains(&sx) || !(0..self.size).contains(&sy) {
            return Err(ConfigError::Invalid(format!(
                "spawn ({sx}, {sy}) lies outside the {0}x{0} grid",
                self.size
            )));
        }
        if !(0.0..=1.0).contains(&self.invisible_prob) {
            return Err(ConfigError::Invalid(format!(
                "invisible_prob {} must be a probability in [0, 1]",
                self.invisible_prob
            )));
        }
        for (name, v) in [
            ("visible_reward", self.visible_reward),
            ("invisible_reward", self.invisible_reward),
            ("closer_reward", self.closer_reward),
            ("away_reward", self.away_reward),
            ("wall_reward", self.wall_reward),
        ] {
            if !v.is_finite() {
                return Err(ConfigError::Invalid(format!(
                    "{name} must be finite, got {v}"
                )));
            }
        }
        Ok(())
    }
}
