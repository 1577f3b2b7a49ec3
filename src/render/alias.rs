//! Walker's alias method (Vose's construction): a discrete distribution
//! sampled in O(1) from one uniform number — which light piece to sample,
//! whatever the number of emitting triangles.

/// A distribution over `0..n`.
#[derive(Clone, Debug)]
pub struct AliasTable {
    /// Per bucket: the probability of keeping it, and where to go otherwise.
    prob: Vec<f32>,
    alias: Vec<u32>,
}

impl AliasTable {
    /// The distribution proportional to `weights` (non-negative, not all
    /// zero; all zero gives the uniform one).
    pub fn new(weights: &[f64]) -> Self {
        let n = weights.len();
        let total: f64 = weights.iter().sum();
        let scaled: Vec<f64> = if total > 0.0 {
            weights.iter().map(|w| w * n as f64 / total).collect()
        } else {
            vec![1.0; n]
        };
        let mut prob = vec![1.0f32; n];
        let mut alias: Vec<u32> = (0..n as u32).collect();
        let (mut small, mut large): (Vec<usize>, Vec<usize>) =
            (0..n).partition(|&i| scaled[i] < 1.0);
        let mut scaled = scaled;
        while let (Some(&s), Some(&l)) = (small.last(), large.last()) {
            small.pop();
            prob[s] = scaled[s] as f32;
            alias[s] = l as u32;
            scaled[l] -= 1.0 - scaled[s];
            if scaled[l] < 1.0 {
                large.pop();
                small.push(l);
            }
        }
        // What is left is 1 up to rounding: keep it.
        AliasTable { prob, alias }
    }

    pub fn len(&self) -> usize {
        self.prob.len()
    }

    pub fn is_empty(&self) -> bool {
        self.prob.is_empty()
    }

    /// The bucket for `u` in [0, 1): its integer part of u·n chooses a
    /// bucket, the fraction whether to keep it.
    #[inline]
    pub fn sample(&self, u: f32) -> usize {
        let n = self.prob.len();
        let x = u * n as f32;
        let i = (x as usize).min(n - 1);
        let frac = x - i as f32;
        if frac < self.prob[i] {
            i
        } else {
            self.alias[i] as usize
        }
    }

    /// The tables, for lanes that sample it by gathers.
    pub fn tables(&self) -> (&[f32], &[u32]) {
        (&self.prob, &self.alias)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frequencies_follow_the_weights() {
        let w = [1.0, 0.0, 3.0, 0.5, 2.5, 1e-3];
        let t = AliasTable::new(&w);
        let n = 1_000_000;
        let mut count = [0u32; 6];
        for i in 0..n {
            count[t.sample((i as f32 + 0.5) / n as f32)] += 1;
        }
        let total: f64 = w.iter().sum();
        for k in 0..6 {
            let want = w[k] / total;
            let got = count[k] as f64 / n as f64;
            // Stratified u: the frequencies are exact to the bucket
            // resolution, far inside any sampling error.
            assert!((got - want).abs() < 1e-4, "bucket {k}: {got} vs {want}");
        }
        assert_eq!(count[1], 0, "a zero weight is never chosen");
    }
}
