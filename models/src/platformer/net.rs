//! The appendix's Mario networks, defined once: the scoring CNN on one
//! 4x12x12 sub-region, the dynamics CNN on a 4x30x30 crop plus history
//! vectors, and RUDDER's CNN.
//!
//! Each has a config (its shapes) and plain-array weights
//! ([`ScoreCnnParams`], [`DynamicsCnnParams`], [`RudderCnnParams`]): what
//! checkpoints store and every path loads. The burn layers are written once
//! over either convolution path ([`ConvStack`]); the hand-written step
//! ([`super::net_grad`]) and the inference ([`super::net_infer`]) read the
//! same weights, and `net_paths` tests that all of them agree.

use crate::error::{Error, Result};
use crate::layer::{
    ConvParams, ConvStack, LayerParams, check_conv_chain, check_linear, conv_chain, conv_out,
    linear_export, linear_init, linear_module,
};
use crate::rudder::{RudderConfig, RudderParams};
use burn::nn::Linear;
use burn::prelude::*;
use burn::tensor::activation::relu;
use sap_envs::Invalid;
use sap_envs::platformer::{Frames, RegionLayout};
use sap_envs::seed;
use serde::{Deserialize, Serialize};

/// Position shifts are fed to and read from the dynamics network in units of
/// this many pixels (of the 84x84 frame), keeping its inputs near 1.
pub const SHIFT_SCALE: f32 = 4.0;
/// Previous actions and shifts a rollout remembers (the appendix's 3).
pub const HISTORY: usize = 3;

/// The scoring CNN's shape (appendix: 4x12x12 in, convs of 8 and 16 channels,
/// FC 128, out 5 actions x 8 relative positions).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ScoreCnnConfig {
    pub in_channels: usize,
    pub side: usize,
    pub channels: [usize; 2],
    pub hidden: usize,
    pub actions: usize,
    pub positions: usize,
    /// Frames of the observation the net was trained on; planning and the
    /// explorer feed it the same.
    pub frames: Frames,
    /// Where its sub-regions sit (nets with one position read the whole view).
    pub layout: RegionLayout,
}

impl Default for ScoreCnnConfig {
    fn default() -> Self {
        Self {
            in_channels: 4,
            side: 12,
            channels: [8, 16],
            hidden: 128,
            actions: 5,
            positions: 8,
            frames: Frames::Stack,
            layout: RegionLayout::Window,
        }
    }
}

impl ScoreCnnConfig {
    pub fn input_len(&self) -> usize {
        self.in_channels * self.side * self.side
    }

    pub fn outputs(&self) -> usize {
        self.actions * self.positions
    }

    /// Sides of the input and of each convolution's output.
    pub fn sides(&self) -> [usize; 3] {
        let o1 = conv_out(self.side);
        [self.side, o1, conv_out(o1)]
    }

    /// Values the FC layer reads: the last convolution's maps.
    pub fn flat(&self) -> usize {
        self.channels[1] * self.sides()[2].pow(2)
    }
}

/// The scoring CNN's weights.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ScoreCnnParams {
    pub config: ScoreCnnConfig,
    pub c1: ConvParams,
    pub c2: ConvParams,
    pub fc: LayerParams,
    pub out: LayerParams,
}

impl ScoreCnnParams {
    pub fn init(config: &ScoreCnnConfig, seed: u64) -> Self {
        let mut rng = seed::rng(seed);
        let [a, b] = config.channels;
        ScoreCnnParams {
            c1: ConvParams::init(&mut rng, config.in_channels, a),
            c2: ConvParams::init(&mut rng, a, b),
            fc: linear_init(&mut rng, config.flat(), config.hidden),
            out: linear_init(&mut rng, config.hidden, config.outputs()),
            config: config.clone(),
        }
    }

    /// Shapes chain and every weight is finite (for loaded checkpoints).
    pub fn validate(&self) -> Result<()> {
        let c = &self.config;
        self.c1.check(c.in_channels, "c1")?;
        self.c2.check(c.channels[0], "c2")?;
        if self.c2.c_out != c.channels[1] || self.c1.c_out != c.channels[0] {
            return Err(Error::data("conv channels differ from the config"));
        }
        check_linear(&self.fc, c.flat(), c.hidden, "fc")?;
        check_linear(&self.out, c.hidden, c.outputs(), "out")
    }
}

/// Scorers fitted beside SAP's to the same labels from other seeds (the
/// `sap-ensemble` network); planning averages them with SAP's.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ScoreEnsemble {
    pub members: Vec<ScoreCnnParams>,
}

impl ScoreEnsemble {
    /// At least one member, each valid, all of one shape and view.
    pub fn validate(&self) -> Result<()> {
        let Some(first) = self.members.first() else {
            return Err(Error::data("an ensemble without members"));
        };
        for m in &self.members {
            m.validate()?;
            if m.config != first.config {
                return Err(Error::data(
                    "the ensemble's members differ in shape or view",
                ));
            }
        }
        Ok(())
    }
}

/// The scoring CNN in burn over either convolution path ([`ConvStack`]):
/// channels-first sub-regions `[n, 4 * 12 * 12] -> [n, actions * positions]`
/// (row `a * positions + l`).
#[derive(Module, Debug)]
pub struct ScoreCnn<S> {
    pub(crate) convs: S,
    fc: Linear,
    out: Linear,
}

impl<S: ConvStack> ScoreCnn<S> {
    pub fn new(p: &ScoreCnnParams, device: &Device) -> Self {
        let c = &p.config;
        ScoreCnn {
            convs: S::new(&[&p.c1, &p.c2], c.in_channels, c.side, device),
            fc: linear_module(&p.fc, device),
            out: linear_module(&p.out, device),
        }
    }

    pub fn forward(&self, x: Tensor<2>) -> Tensor<2> {
        self.head(self.convs.flat(x))
    }

    /// The layers after the convolutions, on their flattened maps.
    pub(crate) fn head(&self, flat: Tensor<2>) -> Tensor<2> {
        self.out.forward(relu(self.fc.forward(flat)))
    }

    pub fn export(&self, config: &ScoreCnnConfig) -> Result<ScoreCnnParams> {
        let [c1, c2]: [ConvParams; 2] = self
            .convs
            .export()?
            .try_into()
            .map_err(|_| Error::Internal("the scoring CNN has two convolutions".into()))?;
        let p = ScoreCnnParams {
            config: config.clone(),
            c1,
            c2,
            fc: linear_export(&self.fc)?,
            out: linear_export(&self.out)?,
        };
        p.validate()?;
        Ok(p)
    }
}

impl ScoreCnnParams {
    /// The same network with its outputs multiplied by `k`, e.g. to fold the
    /// label scale of training into the weights so inference needs none.
    pub fn scaled(mut self, k: f32) -> Self {
        self.out.weight.iter_mut().for_each(|w| *w *= k);
        self.out.bias.iter_mut().for_each(|b| *b *= k);
        self
    }
}

/// The dynamics CNN's shape (appendix: a 4x30x30 crop through four convs of
/// 8, 16, 32, 64 channels and a global max pool; the current and 3 previous
/// actions one-hot, the 3 last position shifts and the planning step one-hot,
/// each through a 64-unit encoder; FC 128; a position-shift head and a done head).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DynamicsCnnConfig {
    pub in_channels: usize,
    pub side: usize,
    pub channels: [usize; 4],
    pub encoder: usize,
    pub hidden: usize,
    pub actions: usize,
    /// Previous actions and position shifts fed back.
    pub history: usize,
    /// Planning steps (the one-hot's length).
    pub horizon: usize,
    /// `"stack"` (the paper's four frames; what a checkpoint without this
    /// field was trained on) or `"newest"` (the authors' code crops the newest
    /// frame only, `dynamics/mario/preprocess.py`; the platformer's default).
    pub frames: Frames,
}

impl Default for DynamicsCnnConfig {
    fn default() -> Self {
        Self {
            in_channels: 4,
            side: 30,
            channels: [8, 16, 32, 64],
            encoder: 64,
            hidden: 128,
            actions: 5,
            history: 3,
            horizon: 10,
            frames: Frames::Stack,
        }
    }
}

impl DynamicsCnnConfig {
    /// Bounds a config file can ask for (the platformer's frames have 4
    /// channels and 5 actions; crops fit the 84x84 frame).
    pub fn validate(&self) -> Result<(), Invalid> {
        if self.in_channels != 4 || self.actions != 5 {
            return Err(Invalid(
                "in_channels must be 4 and actions 5 (the platformer's)".into(),
            ));
        }
        if !(4..=84).contains(&self.side) {
            return Err(Invalid(format!("side = {} is outside 4..=84", self.side)));
        }
        if self.channels.iter().any(|&c| !(1..=512).contains(&c))
            || !(1..=4096).contains(&self.encoder)
            || !(1..=4096).contains(&self.hidden)
        {
            return Err(Invalid(
                "channels, encoder and hidden must be in 1..=512, 1..=4096, 1..=4096".into(),
            ));
        }
        if self.history != HISTORY {
            return Err(Invalid(format!("history must be {}", HISTORY)));
        }
        if !(1..=crate::plan::MAX_HORIZON).contains(&self.horizon) {
            return Err(Invalid(format!(
                "horizon = {} is outside 1..={}",
                self.horizon,
                crate::plan::MAX_HORIZON
            )));
        }
        Ok(())
    }

    pub fn crop_len(&self) -> usize {
        self.in_channels * self.side * self.side
    }

    /// One-hot of the current and previous actions.
    pub fn actions_len(&self) -> usize {
        (self.history + 1) * self.actions
    }

    /// The previous position shifts, `(dx, dy)` each.
    pub fn shifts_len(&self) -> usize {
        2 * self.history
    }
}

/// The dynamics CNN's weights.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DynamicsCnnParams {
    pub config: DynamicsCnnConfig,
    pub convs: Vec<ConvParams>,
    pub enc_actions: LayerParams,
    pub enc_shifts: LayerParams,
    pub enc_step: LayerParams,
    pub fc: LayerParams,
    /// `(dx, dy)` of the next position.
    pub shift: LayerParams,
    /// Logit of the episode ending with this step.
    pub done: LayerParams,
}

impl DynamicsCnnParams {
    pub fn init(config: &DynamicsCnnConfig, seed: u64) -> Self {
        let mut rng = seed::rng(seed);
        let convs = conv_chain(&mut rng, config.in_channels, &config.channels);
        let e = config.encoder;
        DynamicsCnnParams {
            convs,
            enc_actions: linear_init(&mut rng, config.actions_len(), e),
            enc_shifts: linear_init(&mut rng, config.shifts_len(), e),
            enc_step: linear_init(&mut rng, config.horizon, e),
            fc: linear_init(&mut rng, config.channels[3] + 3 * e, config.hidden),
            shift: linear_init(&mut rng, config.hidden, 2),
            done: linear_init(&mut rng, config.hidden, 1),
            config: config.clone(),
        }
    }

    pub fn validate(&self) -> Result<()> {
        let c = &self.config;
        check_conv_chain(&self.convs, c.in_channels, &c.channels)?;
        let e = c.encoder;
        check_linear(&self.enc_actions, c.actions_len(), e, "enc_actions")?;
        check_linear(&self.enc_shifts, c.shifts_len(), e, "enc_shifts")?;
        check_linear(&self.enc_step, c.horizon, e, "enc_step")?;
        check_linear(&self.fc, c.channels[3] + 3 * e, c.hidden, "fc")?;
        check_linear(&self.shift, c.hidden, 2, "shift")?;
        check_linear(&self.done, c.hidden, 1, "done")
    }
}

/// The dynamics CNN in burn over either convolution path ([`ConvStack`]):
/// `(crops [n, 4 * 30 * 30], actions, shifts, step) -> (shift [n, 2], done logit [n, 1])`.
#[derive(Module, Debug)]
pub struct DynamicsCnn<S> {
    convs: S,
    enc_actions: Linear,
    enc_shifts: Linear,
    enc_step: Linear,
    fc: Linear,
    shift: Linear,
    done: Linear,
}

impl<S: ConvStack> DynamicsCnn<S> {
    pub fn new(p: &DynamicsCnnParams, device: &Device) -> Self {
        let convs: Vec<&ConvParams> = p.convs.iter().collect();
        DynamicsCnn {
            convs: S::new(&convs, p.config.in_channels, p.config.side, device),
            enc_actions: linear_module(&p.enc_actions, device),
            enc_shifts: linear_module(&p.enc_shifts, device),
            enc_step: linear_module(&p.enc_step, device),
            fc: linear_module(&p.fc, device),
            shift: linear_module(&p.shift, device),
            done: linear_module(&p.done, device),
        }
    }

    /// The conv trunk: crops to `[n, 64]` (a global max pool).
    pub fn trunk(&self, crops: Tensor<2>) -> Tensor<2> {
        self.convs.pooled(crops)
    }

    pub fn forward(
        &self,
        crops: Tensor<2>,
        actions: Tensor<2>,
        shifts: Tensor<2>,
        step: Tensor<2>,
    ) -> (Tensor<2>, Tensor<2>) {
        let h = Tensor::cat(
            vec![
                self.trunk(crops),
                relu(self.enc_actions.forward(actions)),
                relu(self.enc_shifts.forward(shifts)),
                relu(self.enc_step.forward(step)),
            ],
            1,
        );
        let h = relu(self.fc.forward(h));
        (self.shift.forward(h.clone()), self.done.forward(h))
    }

    pub fn export(&self, config: &DynamicsCnnConfig) -> Result<DynamicsCnnParams> {
        let p = DynamicsCnnParams {
            config: config.clone(),
            convs: self.convs.export()?,
            enc_actions: linear_export(&self.enc_actions)?,
            enc_shifts: linear_export(&self.enc_shifts)?,
            enc_step: linear_export(&self.enc_step)?,
            fc: linear_export(&self.fc)?,
            shift: linear_export(&self.shift)?,
            done: linear_export(&self.done)?,
        };
        p.validate()?;
        Ok(p)
    }
}

/// Mario's five actions, one-hot beside RUDDER's CNN features.
pub const RUDDER_ACTIONS: usize = 5;

/// The appendix's RUDDER for Mario (`[rudder_net]`).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RudderCnnConfig {
    /// Side of the newest frame's crop around the agent (the dynamics crop's).
    pub side: usize,
    /// The four convolutions' output channels (3x3, stride 2) after the 1 input channel.
    pub channels: [usize; 4],
    /// The layer after the convolutions: features per step.
    pub features: usize,
    /// The LSTM (64 units) and the down-sampling (every 2nd step).
    pub lstm: RudderConfig,
}

impl Default for RudderCnnConfig {
    fn default() -> Self {
        Self {
            side: 30,
            channels: [3, 8, 16, 32],
            features: 64,
            lstm: RudderConfig {
                hidden: 64,
                stride: 2,
            },
        }
    }
}

impl RudderCnnConfig {
    pub fn validate(&self) -> Result<(), Invalid> {
        self.lstm.validate()?;
        if !(4..=84).contains(&self.side) {
            return Err(Invalid(format!("side = {} is outside 4..=84", self.side)));
        }
        if self.channels.iter().any(|&c| !(1..=256).contains(&c))
            || !(1..=1024).contains(&self.features)
        {
            return Err(Invalid(
                "channels and features must be in 1..=256 and 1..=1024".into(),
            ));
        }
        Ok(())
    }

    pub fn crop_len(&self) -> usize {
        self.side * self.side
    }

    /// The last convolution's output side.
    pub fn last_side(&self) -> usize {
        (0..4).fold(self.side, |s, _| conv_out(s))
    }

    pub fn flat(&self) -> usize {
        self.channels[3] * self.last_side().pow(2)
    }

    /// What the LSTM reads per step: the CNN's features and the action one-hot.
    pub fn step_len(&self) -> usize {
        self.features + RUDDER_ACTIONS
    }
}

/// Mario RUDDER's weights: the CNN, its feature layer, the LSTM.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RudderCnnParams {
    pub config: RudderCnnConfig,
    pub convs: Vec<ConvParams>,
    pub fc: LayerParams,
    pub lstm: RudderParams,
}

impl RudderCnnParams {
    pub fn init(config: &RudderCnnConfig, seed: u64) -> Self {
        let mut rng = seed::rng(seed);
        let convs = conv_chain(&mut rng, 1, &config.channels);
        Self {
            convs,
            fc: linear_init(&mut rng, config.flat(), config.features),
            lstm: RudderParams::init(&config.lstm, config.step_len(), seed::derive(seed, "lstm")),
            config: config.clone(),
        }
    }

    pub fn validate(&self) -> Result<()> {
        let c = &self.config;
        c.validate()?;
        check_conv_chain(&self.convs, 1, &c.channels)?;
        check_linear(&self.fc, c.flat(), c.features, "fc")?;
        self.lstm.validate()?;
        if self.lstm.features != c.step_len() || self.lstm.config != c.lstm {
            return Err(Error::data("the LSTM differs from the config"));
        }
        Ok(())
    }
}

impl crate::checkpoint::Checked for RudderCnnParams {
    fn check(&self) -> Result<()> {
        self.validate()
    }
}
