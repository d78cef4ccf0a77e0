//! What a scorer learned, against the hidden reward: each object category's
//! score, and their rank correlation.

use crate::scorer::ScoringNet;
use sap_envs::ContingentView;
use sap_envs::gridworld::{GridState, Gridworld, MOVES, action_region};

/// Learned score of each object category: the score of stepping onto a cell
/// of that (noise-free) category, minus that of stepping onto an empty cell,
/// with every other sub-region empty, averaged over the four moves.
pub fn category_scores(net: &ScoringNet, env: &Gridworld) -> Vec<f32> {
    let cats = env.categories();
    let (l, f) = (env.view_shape().regions, env.config().feature_dim);
    let empty_view: Vec<f32> = (0..l)
        .flat_map(|_| cats.feature(cats.empty()).to_vec())
        .collect();
    let actions = MOVES.len();
    let mut views = empty_view.clone();
    for c in 0..cats.objects() {
        for a in 0..actions {
            let mut v = empty_view.clone();
            let r = action_region(env.config(), a);
            v[r * f..(r + 1) * f].copy_from_slice(cats.feature(c));
            views.extend(v);
        }
    }
    let s = net.step_scores(&views);
    (0..cats.objects())
        .map(|c| {
            (0..actions)
                .map(|a| s[(1 + c * actions + a) * actions + a] - s[a])
                .sum::<f32>()
                / actions as f32
        })
        .collect()
}

/// Per-category mean of the learned step score over every real move into a
/// cell of that category in `env`'s layout (real, noisy views), for the
/// categories that occur there; paired with their hidden rewards.
pub fn layout_category_scores(net: &ScoringNet, env: &Gridworld) -> (Vec<f32>, Vec<f32>) {
    let n = env.config().size;
    let r = env.config().view_radius;
    let cats = env.categories().clone();
    let mut states = vec![];
    let mut targets = vec![];
    for row in 0..n {
        for col in 0..n {
            for (a, (dr, dc)) in MOVES.iter().enumerate() {
                let (tr, tc) = (row as i32 + dr, col as i32 + dc);
                if (0..n as i32).contains(&tr) && (0..n as i32).contains(&tc) {
                    let s = GridState::start(n, row as u16, col as u16);
                    let cat = env.category_at(&s, tr as usize + r, tc as usize + r);
                    states.push((s, a));
                    targets.push(cat);
                }
            }
        }
    }
    let views: Vec<f32> = states.iter().flat_map(|(s, _)| env.view(s)).collect();
    let scores = net.step_scores(&views);
    let mut sum = vec![0.0f32; cats.objects()];
    let mut count = vec![0usize; cats.objects()];
    for (i, ((_, a), &c)) in states.iter().zip(&targets).enumerate() {
        sum[c] += scores[i * MOVES.len() + a];
        count[c] += 1;
    }
    (0..cats.objects())
        .filter(|&c| count[c] > 0)
        .map(|c| (sum[c] / count[c] as f32, cats.hidden_reward(c)))
        .unzip()
}

/// Spearman rank correlation (average ranks for ties).
pub fn spearman(a: &[f32], b: &[f32]) -> f64 {
    fn ranks(x: &[f32]) -> Vec<f64> {
        let mut idx: Vec<usize> = (0..x.len()).collect();
        idx.sort_by(|&i, &j| x[i].total_cmp(&x[j]));
        let mut r = vec![0.0; x.len()];
        let mut i = 0;
        while i < idx.len() {
            let mut j = i;
            while j + 1 < idx.len() && x[idx[j + 1]] == x[idx[i]] {
                j += 1;
            }
            for &k in &idx[i..=j] {
                r[k] = (i + j) as f64 / 2.0;
            }
            i = j + 1;
        }
        r
    }
    let (ra, rb) = (ranks(a), ranks(b));
    let n = ra.len() as f64;
    let (ma, mb) = (ra.iter().sum::<f64>() / n, rb.iter().sum::<f64>() / n);
    let cov: f64 = ra.iter().zip(&rb).map(|(x, y)| (x - ma) * (y - mb)).sum();
    let va: f64 = ra.iter().map(|x| (x - ma).powi(2)).sum();
    let vb: f64 = rb.iter().map(|y| (y - mb).powi(2)).sum();
    if va == 0.0 || vb == 0.0 {
        0.0
    } else {
        cov / (va * vb).sqrt()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spearman_of_known_orders() {
        assert!((spearman(&[1.0, 2.0, 3.0], &[10.0, 20.0, 30.0]) - 1.0).abs() < 1e-12);
        assert!((spearman(&[1.0, 2.0, 3.0], &[3.0, 2.0, 1.0]) + 1.0).abs() < 1e-12);
        assert!((spearman(&[1.0, 1.0, 2.0], &[1.0, 2.0, 3.0]) - 0.866_025).abs() < 1e-5);
    }
}
