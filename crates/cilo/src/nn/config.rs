//! Architecture configurations of M, pi and D (SPEC.md, "The three networks").

use super::activations::Activation;
use super::error::{NnError, Result};

/// Which of the paper's bodies a network has.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum Arch {
    /// M and pi: five tanh layers with two self-attention blocks (Table 1).
    AttentionMlp,
    /// D of Table 1: three tanh layers, dropout after the second and third.
    Discriminator,
    /// D of the authors' code: the same shape but LeakyReLU (and usually 32 wide).
    NarrowDiscriminator,
}

/// Everything needed to build (and rebuild from a checkpoint) one network.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct NetConfig {
    /// The body.
    pub arch: Arch,
    /// Input width.
    pub input: usize,
    /// Output width.
    pub output: usize,
    /// Hidden width.
    pub hidden: usize,
    /// Query/key channels are `hidden / attention_reduction` (SAGAN: 8).
    pub attention_reduction: usize,
    /// Dropout probability of D (0.5).
    pub dropout: f64,
    /// LeakyReLU negative slope of the narrow D (0.01, PyTorch's default).
    pub leaky_slope: f64,
    /// Seed of the initialisation and of the dropout masks.
    pub seed: u64,
}

impl NetConfig {
    fn attention(input: usize, output: usize) -> Self {
        NetConfig {
            arch: Arch::AttentionMlp,
            input,
            output,
            hidden: 512.max(2 * input),
            attention_reduction: 8,
            dropout: 0.0,
            leaky_slope: 0.01,
            seed: 0,
        }
    }

    /// The inverse dynamics model M: input concat(s, s') (2 * `state_dim`), output the action.
    /// Hidden width max(512, 2 * input), as the authors' code.
    pub fn inverse_dynamics(state_dim: usize, action_dim: usize) -> Self {
        Self::attention(2 * state_dim, action_dim)
    }

    /// The policy pi: input s, output the action. Hidden width max(512, 2 * input).
    pub fn policy(state_dim: usize, action_dim: usize) -> Self {
        Self::attention(state_dim, action_dim)
    }

    /// The discriminator D of Table 1 on a signature of `signature_len` terms: 512 wide, tanh,
    /// dropout 0.5, two logits (agent, expert).
    pub fn discriminator(signature_len: usize) -> Self {
        NetConfig {
            arch: Arch::Discriminator,
            input: signature_len,
            output: 2,
            hidden: 512,
            attention_reduction: 8,
            dropout: 0.5,
            leaky_slope: 0.01,
            seed: 0,
        }
    }

    /// The authors' code's D: 32 wide, LeakyReLU, dropout 0.5.
    pub fn discriminator_narrow(signature_len: usize) -> Self {
        NetConfig {
            arch: Arch::NarrowDiscriminator,
            hidden: 32,
            ..Self::discriminator(signature_len)
        }
    }

    /// Sets the hidden width.
    pub fn with_hidden(mut self, hidden: usize) -> Self {
        self.hidden = hidden;
        self
    }

    /// Sets the seed.
    pub fn with_seed(mut self, seed: u64) -> Self {
        self.seed = seed;
        self
    }

    /// Checks the values.
    pub fn validate(&self) -> Result<()> {
        let bad = |m: &str| Err(NnError::Config(m.to_string()));
        if self.input == 0 || self.output == 0 || self.hidden == 0 {
            return bad("input, output and hidden widths must be positive");
        }
        if self.arch == Arch::AttentionMlp
            && (self.attention_reduction == 0 || self.hidden / self.attention_reduction == 0)
        {
            return bad("hidden / attention_reduction must be at least 1");
        }
        if !(0.0..1.0).contains(&self.dropout) {
            return bad("dropout must be in [0, 1)");
        }
        if !(self.leaky_slope >= 0.0 && self.leaky_slope.is_finite()) {
            return bad("leaky_slope must be finite and >= 0");
        }
        Ok(())
    }

    /// The hidden activation of this body.
    pub(crate) fn hidden_activation(&self) -> Activation {
        match self.arch {
            Arch::NarrowDiscriminator => Activation::LeakyRelu(self.leaky_slope),
            _ => Activation::Tanh,
        }
    }
}
