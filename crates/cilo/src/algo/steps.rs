//! The pieces of one iteration, each a function that `cilo.rs` calls in order.

use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;

use super::rollout::Episode;
use super::transitions::{pair_inputs, Normaliser, Transitions};
use crate::config::{AdmissionRule, Config, PolicyConfig, PolicyTargets, TargetBounds};
use crate::nn::{BatchSource, Model, NnError};

/// Rows per inference call when M sweeps a data set (bounds its buffers).
const PREDICT_ROWS: usize = 1024;

/// Step 1: one pass of M over the concatenation of `parts` (I_pre.train, then I_s.train), or
/// its first `max_steps` mini-batches; returns its mean loss. Mini-batches are assembled row by
/// row, so the pass costs no copy of the (ever-growing) data.
pub fn train_inverse_model(
    m: &mut Model<f32>,
    parts: &[&Transitions],
    norm: &Normaliser,
    batch: usize,
    max_steps: Option<usize>,
    rng: &mut ChaCha8Rng,
) -> Result<f64, NnError> {
    let source = PairRows { parts, norm };
    m.train_steps_from(&source, batch, max_steps, rng)
}

/// M's training rows `([norm(s), norm(s')], a)` over several transition sets in order.
struct PairRows<'a> {
    parts: &'a [&'a Transitions],
    norm: &'a Normaliser,
}

impl BatchSource<f32> for PairRows<'_> {
    fn rows(&self) -> usize {
        self.parts.iter().map(|p| p.len()).sum()
    }

    fn classes(&self) -> bool {
        false
    }

    fn gather(&self, rows: &[usize], x: &mut Vec<f32>, y: &mut Vec<f32>, _: &mut Vec<usize>) {
        for &r in rows {
            let (mut part, mut i) = (0, r);
            while i >= self.parts[part].len() {
                i -= self.parts[part].len();
                part += 1;
            }
            let t = self.parts[part];
            let (d, a) = (t.obs_dim, t.act_dim);
            x.extend(self.norm.apply_row(&t.states[i * d..(i + 1) * d]));
            x.extend(self.norm.apply_row(&t.next_states[i * d..(i + 1) * d]));
            y.extend_from_slice(&t.actions[i * a..(i + 1) * a]);
        }
    }
}

/// M's error on the concatenation of `parts` (I_pre.val, then I_s.val): the per-dimension mean
/// squared error (the original uses it as the exploration's standard deviation) and the mean
/// absolute error.
pub fn inverse_model_error(
    m: &mut Model<f32>,
    parts: &[&Transitions],
    norm: &Normaliser,
) -> Result<(Vec<f64>, f64), NnError> {
    let a = parts.first().map_or(0, |p| p.act_dim);
    let mut sq = vec![0.0f64; a];
    let mut abs = 0.0f64;
    let mut rows = 0usize;
    for val in parts {
        rows += val.len();
        let pred = label_expert(m, val, norm)?;
        for (p, t) in pred.chunks_exact(a).zip(val.actions.chunks_exact(a)) {
            for j in 0..a {
                let e = f64::from(p[j] - t[j]);
                sq[j] += e * e;
                abs += e.abs();
            }
        }
    }
    let n = rows.max(1) as f64;
    Ok((
        sq.iter().map(|s| s / n).collect(),
        abs / (n * a.max(1) as f64),
    ))
}

/// Step 2: M's action labels for the pairs `(s_t, s_{t+1})` of `pairs` (the expert's, or any
/// transition set), `(n, |a|)`. In chunks, so the activations stay small.
pub fn label_expert(
    m: &mut Model<f32>,
    pairs: &Transitions,
    norm: &Normaliser,
) -> Result<Vec<f32>, NnError> {
    let mut labels = Vec::with_capacity(pairs.actions.len());
    let d = pairs.obs_dim;
    for start in (0..pairs.len()).step_by(PREDICT_ROWS) {
        let end = (start + PREDICT_ROWS).min(pairs.len());
        let x = pair_inputs(
            &pairs.states[start * d..end * d],
            &pairs.next_states[start * d..end * d],
            d,
            norm,
        );
        labels.extend_from_slice(m.predict(&x)?);
    }
    Ok(labels)
}

/// Step 3: one pass of pi over the expert's states, each repeated `repeat` times, towards
/// `labels` plus exploration noise `Normal(0, sigma)` (none when `sigma` is `None`), clipped to
/// the action bounds unless `pi.target_bounds` is `free`. Returns the mean loss.
#[allow(clippy::too_many_arguments)]
pub fn train_policy(
    pi: &mut Model<f32>,
    expert_states: &[f32],
    labels: &[f32],
    sigma: Option<&[f64]>,
    bounds: (&[f64], &[f64]),
    norm: &Normaliser,
    cfg: &Config,
    rng: &mut ChaCha8Rng,
) -> Result<f64, NnError> {
    let a = bounds.0.len();
    let x_once = norm.apply(expert_states);
    let y = policy_targets(labels, sigma, bounds, cfg, rng);
    let source = RepeatedRows {
        x: &x_once,
        width: x_once.len() / (labels.len() / a).max(1),
        y: &y,
        a,
    };
    pi.train_epoch_from(&source, cfg.pi.batch, rng)
}

/// pi's targets for one pass: the labels repeated `cfg.pi.repeat` times, each entry drawn from
/// `Normal(label, sigma)` when `sigma` is given (exploration) and clipped to the bounds unless
/// `cfg.pi.target_bounds` is `free`.
fn policy_targets(
    labels: &[f32],
    sigma: Option<&[f64]>,
    bounds: (&[f64], &[f64]),
    cfg: &Config,
    rng: &mut ChaCha8Rng,
) -> Vec<f32> {
    let a = bounds.0.len();
    let mut y = Vec::with_capacity(labels.len() * cfg.pi.repeat);
    for _ in 0..cfg.pi.repeat {
        for row in labels.chunks_exact(a) {
            for j in 0..a {
                let (lo, hi) = (bounds.0[j], bounds.1[j]);
                let target = match (cfg.pi.targets, sigma) {
                    (PolicyTargets::UniformRandom, _) => rng.random_range(lo..=hi),
                    (PolicyTargets::Labels, Some(s)) => {
                        f64::from(row[j]) + s[j] * rng.sample::<f64, _>(StandardNormal)
                    }
                    (PolicyTargets::Labels, None) => f64::from(row[j]),
                };
                let target = match cfg.pi.target_bounds {
                    TargetBounds::Clip => target.clamp(lo, hi),
                    TargetBounds::Free => target,
                };
                y.push(target as f32);
            }
        }
    }
    y
}

/// pi's Adam learning rate at iteration `it` of `iterations`: `lr` throughout, or with
/// `lr_final > 0` a geometric fall from `lr` at iteration 0 to `lr_final` at the last one
/// (`iterations` is the run's count now: an extended run's fall is recomputed over its new
/// count; an `it` past the last, which no run reaches, is held at `lr_final`).
pub fn policy_lr(pi: &PolicyConfig, it: usize, iterations: usize) -> f64 {
    if pi.lr_final <= 0.0 || iterations < 2 {
        return pi.lr;
    }
    let progress = (it as f64 / (iterations - 1) as f64).min(1.0);
    pi.lr * (pi.lr_final / pi.lr).powf(progress)
}

/// pi's training rows: the expert's states repeated (row `r` is state `r mod n`) with one
/// target per repetition.
struct RepeatedRows<'a> {
    x: &'a [f32],
    width: usize,
    y: &'a [f32],
    a: usize,
}

impl BatchSource<f32> for RepeatedRows<'_> {
    fn rows(&self) -> usize {
        self.y.len() / self.a
    }

    fn classes(&self) -> bool {
        false
    }

    fn gather(&self, rows: &[usize], x: &mut Vec<f32>, y: &mut Vec<f32>, _: &mut Vec<usize>) {
        let n = self.x.len() / self.width;
        for &r in rows {
            let i = r % n;
            x.extend_from_slice(&self.x[i * self.width..(i + 1) * self.width]);
            y.extend_from_slice(&self.y[r * self.a..(r + 1) * self.a]);
        }
    }
}

/// What step 5 reports.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct DiscriminatorReport {
    /// Mean cross-entropy over the pass.
    pub loss: f64,
    /// Accuracy (eval mode, after the pass) on the agent and expert signatures of the pass.
    pub accuracy: f64,
    /// Per agent episode: D's probability that it is the expert's.
    pub expert_prob: Vec<f64>,
}

/// Step 5: one pass of D (dropout on) over the agent episodes' signatures (class 0) and as many
/// expert signatures drawn with replacement (class 1); then, in eval mode, D's verdict on each.
pub fn train_discriminator(
    d: &mut Model<f32>,
    agent: &[Episode],
    expert_signatures: &[Vec<f32>],
    batch: usize,
    rng: &mut ChaCha8Rng,
) -> Result<DiscriminatorReport, NnError> {
    let n = agent.len();
    // Rows 0..n: the agent's episodes (class 0); rows n..2n: expert signatures drawn with
    // replacement (class 1).
    let picks: Vec<usize> = (0..n)
        .map(|_| rng.random_range(0..expert_signatures.len()))
        .collect();
    let rows = SignatureRows {
        agent,
        expert: expert_signatures,
        picks: &picks,
    };
    let loss = d.train_epoch_from(&rows, batch, rng)?;
    let mut correct = 0usize;
    let mut expert_prob = Vec::with_capacity(n);
    let (mut x, mut unused, mut classes) = (Vec::new(), Vec::new(), Vec::new());
    let all: Vec<usize> = (0..2 * n).collect();
    for chunk in all.chunks(8) {
        x.clear();
        classes.clear();
        rows.gather(chunk, &mut x, &mut unused, &mut classes);
        let logits = d.predict(&x)?;
        for ((l, &row), &class) in logits.chunks_exact(2).zip(chunk).zip(&classes) {
            let p_expert = expert_probability(l);
            if (p_expert > 0.5) == (class == 1) {
                correct += 1;
            }
            if row < n {
                expert_prob.push(p_expert);
            }
        }
    }
    Ok(DiscriminatorReport {
        loss,
        accuracy: correct as f64 / (2 * n).max(1) as f64,
        expert_prob,
    })
}

/// D's probability that an episode is the expert's, from its two logits (agent, expert).
fn expert_probability(logits: &[f32]) -> f64 {
    1.0 / (1.0 + f64::from(logits[0] - logits[1]).exp())
}

/// D's probability that each episode is the expert's, without training D (eval mode: no
/// dropout), in the row chunks D's training report uses.
pub fn discriminator_scores(d: &mut Model<f32>, episodes: &[Episode]) -> Result<Vec<f64>, NnError> {
    let mut probs = Vec::with_capacity(episodes.len());
    let mut x = Vec::new();
    for chunk in episodes.chunks(8) {
        x.clear();
        for e in chunk {
            x.extend_from_slice(&e.signature);
        }
        probs.extend(d.predict(&x)?.chunks_exact(2).map(expert_probability));
    }
    Ok(probs)
}

/// The indices of the `k` highest scores, highest first (ties: the earlier index first; a NaN,
/// a score D could not give, counts as the lowest).
pub fn highest(scores: &[f64], k: usize) -> Vec<usize> {
    let key = |i: usize| {
        if scores[i].is_nan() {
            f64::NEG_INFINITY
        } else {
            scores[i]
        }
    };
    let mut order: Vec<usize> = (0..scores.len()).collect();
    order.sort_by(|&i, &j| key(j).total_cmp(&key(i)).then(i.cmp(&j)));
    order.truncate(k);
    order
}

/// D's rows: the agent's signatures, then the picked expert signatures.
struct SignatureRows<'a> {
    agent: &'a [Episode],
    expert: &'a [Vec<f32>],
    picks: &'a [usize],
}

impl BatchSource<f32> for SignatureRows<'_> {
    fn rows(&self) -> usize {
        self.agent.len() + self.picks.len()
    }

    fn classes(&self) -> bool {
        true
    }

    fn gather(&self, rows: &[usize], x: &mut Vec<f32>, _: &mut Vec<f32>, c: &mut Vec<usize>) {
        let n = self.agent.len();
        for &r in rows {
            if r < n {
                x.extend_from_slice(&self.agent[r].signature);
                c.push(0);
            } else {
                x.extend_from_slice(&self.expert[self.picks[r - n]]);
                c.push(1);
            }
        }
    }
}

/// Step 6: which agent episodes enter `I_s`, by the configured rule (`None`: every one).
pub fn admitted(cfg: &Config, iteration: usize, expert_prob: Option<&[f64]>) -> Vec<bool> {
    let Some(prob) = expert_prob else {
        return vec![true; cfg.rollout_episodes];
    };
    let fooled: Vec<bool> = prob.iter().map(|&p| p > 0.5).collect();
    match cfg.admission.rule {
        AdmissionRule::Fooled => fooled,
        AdmissionRule::AllThenFooled if iteration < cfg.admission.until => vec![true; prob.len()],
        AdmissionRule::AllThenFooled => fooled,
        AdmissionRule::TopFraction => {
            let k = ((prob.len() as f64 * cfg.admission.fraction).round() as usize).min(prob.len());
            let mut keep = vec![false; prob.len()];
            for i in highest(prob, k) {
                keep[i] = true;
            }
            keep
        }
    }
}

/// Adds an admitted episode's transitions to `I_s`: the first `train_fraction` of its steps to
/// the training split, the rest to validation.
pub fn grow(
    train: &mut Transitions,
    val: &mut Transitions,
    episode: &Episode,
    train_fraction: f64,
) {
    let cut = ((episode.len as f64) * train_fraction).round() as usize;
    train.push_path(&episode.states, &episode.actions, 0..cut);
    val.push_path(&episode.states, &episode.actions, cut..episode.len);
}

/// Adds the transitions `t` to `I_s`: the first `round(len * train_fraction)` to the training
/// split, the rest to the validation split.
pub fn grow_with(
    train: &mut Transitions,
    val: &mut Transitions,
    t: &Transitions,
    train_fraction: f64,
) {
    let cut = ((t.len() as f64) * train_fraction).round() as usize;
    let (d, a) = (t.obs_dim, t.act_dim);
    for (part, rows) in [(train, 0..cut), (val, cut..t.len())] {
        part.states
            .extend_from_slice(&t.states[rows.start * d..rows.end * d]);
        part.actions
            .extend_from_slice(&t.actions[rows.start * a..rows.end * a]);
        part.next_states
            .extend_from_slice(&t.next_states[rows.start * d..rows.end * d]);
    }
}

/// Keeps `I_s` within `capacity` transitions (0: no limit) by dropping the oldest: the training
/// split keeps `round(capacity * train_fraction)`, the validation split the rest.
pub fn cap(train: &mut Transitions, val: &mut Transitions, capacity: usize, train_fraction: f64) {
    if capacity == 0 {
        return;
    }
    let train_cap = ((capacity as f64) * train_fraction).round() as usize;
    let val_cap = capacity.saturating_sub(train_cap);
    train.drop_oldest(train.len().saturating_sub(train_cap));
    val.drop_oldest(val.len().saturating_sub(val_cap));
}

/// Mean absolute difference of two equally long vectors.
pub fn mean_abs_diff(a: &[f32], b: &[f32]) -> f64 {
    let sum: f64 = a.iter().zip(b).map(|(x, y)| f64::from((x - y).abs())).sum();
    sum / a.len().max(1) as f64
}

/// Performance P of a return against the references.
pub fn performance(ret: f64, expert: f64, random: f64) -> f64 {
    (ret - random) / (expert - random)
}

/// Mean and (population) standard deviation.
pub fn mean_std(x: &[f64]) -> (f64, f64) {
    if x.is_empty() {
        return (0.0, 0.0);
    }
    let n = x.len() as f64;
    let m = x.iter().sum::<f64>() / n;
    (
        m,
        (x.iter().map(|v| (v - m) * (v - m)).sum::<f64>() / n).sqrt(),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    fn numbered(n: usize) -> Transitions {
        let mut t = Transitions::new(1, 1);
        for i in 0..n {
            t.push(&[i as f64], &[i as f64], &[i as f64 + 0.5]);
        }
        t
    }

    #[test]
    fn the_highest_scores_come_first_and_ties_keep_their_order() {
        assert_eq!(highest(&[0.2, 0.9, 0.5, 0.9, 0.1], 3), vec![1, 3, 2]);
        assert_eq!(highest(&[0.3, 0.3], 5), vec![0, 1]);
        assert!(highest(&[], 2).is_empty());
        // A NaN is never preferred, however it would sort among numbers.
        assert_eq!(
            highest(&[f64::NAN, 0.1, -f64::NAN, 0.0], 4),
            vec![1, 3, 0, 2]
        );
    }

    #[test]
    fn policy_lr_falls_geometrically_from_lr_to_lr_final() {
        let mut cfg = Config::resolve("paper", "InvertedPendulum-v5", None, &[]).unwrap();
        assert_eq!(policy_lr(&cfg.pi, 7, 20), cfg.pi.lr, "off by default");
        cfg.pi.lr = 1e-3;
        cfg.pi.lr_final = 1e-4;
        let at = |it| policy_lr(&cfg.pi, it, 21);
        assert_eq!(at(0), 1e-3);
        assert!((at(10) - 1e-3 * 0.1f64.sqrt()).abs() < 1e-15, "{}", at(10));
        assert!((at(20) - 1e-4).abs() < 1e-15, "{}", at(20));
        assert!(
            (at(30) - 1e-4).abs() < 1e-15,
            "held after the last iteration"
        );
        assert!(
            (1..=20).all(|it| at(it) < at(it - 1)),
            "falls every iteration"
        );
        assert_eq!(
            policy_lr(&cfg.pi, 0, 1),
            1e-3,
            "a one-iteration run keeps lr"
        );
    }

    #[test]
    fn free_targets_keep_the_label_as_their_mean_where_clipped_ones_fall_inside_it() {
        use rand::SeedableRng;
        let mut cfg = Config::resolve("paper", "InvertedPendulum-v5", None, &[]).unwrap();
        cfg.pi.repeat = 20_000;
        assert_eq!(cfg.pi.target_bounds, TargetBounds::Clip, "the paper clips");
        // One action dimension in [-1, 1]; a label on the upper bound, one in the middle.
        let (lo, hi) = (vec![-1.0], vec![1.0]);
        let labels = [1.0f32, 0.0];
        let sigma = [0.2];
        let mean = |y: &[f32], k: usize| {
            let v: Vec<f64> = y.iter().skip(k).step_by(2).map(|&x| f64::from(x)).collect();
            v.iter().sum::<f64>() / v.len() as f64
        };
        let draw = |cfg: &Config| {
            let mut rng = ChaCha8Rng::seed_from_u64(3);
            policy_targets(&labels, Some(&sigma), (&lo, &hi), cfg, &mut rng)
        };
        let clipped = draw(&cfg);
        cfg.pi.target_bounds = TargetBounds::Free;
        let free = draw(&cfg);
        // Each mean is over 20,000 draws of sd 0.2: its own sd is 0.0014.
        assert!(clipped.iter().all(|&x| (-1.0..=1.0).contains(&x)));
        let inside = 0.2 * std::f64::consts::FRAC_1_SQRT_2 / std::f64::consts::PI.sqrt();
        assert!(
            (mean(&clipped, 0) - (1.0 - inside)).abs() < 0.006,
            "clipped at the bound: 1 - 0.2 E[max(N, 0)] = {}, got {}",
            1.0 - inside,
            mean(&clipped, 0)
        );
        assert!(free.iter().any(|&x| x > 1.0), "free targets pass the bound");
        assert!((mean(&free, 0) - 1.0).abs() < 0.006, "{}", mean(&free, 0));
        assert!((mean(&free, 1) - 0.0).abs() < 0.006, "{}", mean(&free, 1));
        // The same noise: where no clip acts, the two forms agree bit for bit.
        for (c, f) in clipped.iter().zip(&free) {
            if (-1.0..=1.0).contains(f) {
                assert_eq!(c, f);
            }
        }
        // Without noise (the greedy tail) a label inside the box is its own target in both.
        let greedy = policy_targets(
            &labels,
            None,
            (&lo, &hi),
            &cfg,
            &mut ChaCha8Rng::seed_from_u64(3),
        );
        assert!(greedy.chunks(2).all(|r| r == [1.0, 0.0]));
    }

    #[test]
    fn cap_drops_the_oldest_and_keeps_the_split() {
        let (mut train, mut val) = (numbered(10), numbered(6));
        cap(&mut train, &mut val, 0, 0.7);
        assert_eq!((train.len(), val.len()), (10, 6), "0 means no limit");
        cap(&mut train, &mut val, 10, 0.7);
        assert_eq!((train.len(), val.len()), (7, 3));
        assert_eq!(train.states, [3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0]);
        assert_eq!(train.next_states[0], 3.5);
        assert_eq!(val.actions, [3.0, 4.0, 5.0]);
        cap(&mut train, &mut val, 100, 0.7);
        assert_eq!(
            (train.len(), val.len()),
            (7, 3),
            "under the limit nothing changes"
        );
    }

    #[test]
    fn top_fraction_keeps_the_most_expert_like() {
        let mut cfg = crate::config::Config::resolve("paper", "Hopper-v5", None, &[]).unwrap();
        cfg.admission.rule = AdmissionRule::TopFraction;
        cfg.admission.fraction = 0.5;
        let keep = admitted(&cfg, 0, Some(&[0.1, 0.9, 0.3, 0.8]));
        assert_eq!(keep, vec![false, true, false, true]);
        cfg.admission.rule = AdmissionRule::Fooled;
        assert_eq!(
            admitted(&cfg, 0, Some(&[0.1, 0.9, 0.3, 0.8])),
            vec![false, true, false, true]
        );
        assert_eq!(admitted(&cfg, 0, Some(&[0.1, 0.2])), vec![false, false]);
        cfg.admission.rule = AdmissionRule::AllThenFooled;
        cfg.admission.until = 3;
        assert_eq!(admitted(&cfg, 2, Some(&[0.1, 0.2])), vec![true, true]);
        assert_eq!(admitted(&cfg, 3, Some(&[0.1, 0.7])), vec![false, true]);
    }

    #[test]
    fn grow_splits_each_episode() {
        let e = Episode {
            states: (0..11).map(f64::from).collect(),
            actions: (0..10).map(f64::from).collect(),
            ret: 0.0,
            rewards: vec![],
            terms: vec![],
            len: 10,
            terminated: true,
            signature: vec![],
        };
        let (mut t, mut v) = (Transitions::new(1, 1), Transitions::new(1, 1));
        grow(&mut t, &mut v, &e, 0.7);
        assert_eq!((t.len(), v.len()), (7, 3));
        assert_eq!(v.states, vec![7.0, 8.0, 9.0]);
        assert_eq!(v.next_states, vec![8.0, 9.0, 10.0]);
    }
}
