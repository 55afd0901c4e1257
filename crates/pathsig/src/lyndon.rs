//! Lyndon words and the expansion of their standard bracketings in the tensor algebra.

use crate::error::SigError;

/// All Lyndon words over the alphabet `0..d` of lengths `1..=depth`, ordered by length, then
/// lexicographically (iisignature's order of the Lyndon basis). Letters are 0-based.
pub fn lyndon_words(d: usize, depth: usize) -> Result<Vec<Vec<usize>>, SigError> {
    let n = logsig_length(d, depth)?;
    let mut by_len: Vec<Vec<Vec<usize>>> = vec![Vec::new(); depth + 1];
    // Duval's generation: every Lyndon word of length <= depth, in lexicographic order.
    let mut w: Vec<usize> = vec![0];
    while !w.is_empty() {
        by_len[w.len()].push(w.clone());
        let m = w.len();
        while w.len() < depth {
            let c = w[w.len() - m];
            w.push(c);
        }
        while let Some(&last) = w.last() {
            if last == d - 1 {
                w.pop();
            } else {
                break;
            }
        }
        if let Some(last) = w.last_mut() {
            *last += 1;
        }
    }
    let out: Vec<Vec<usize>> = by_len.into_iter().flatten().collect();
    debug_assert_eq!(out.len(), n);
    Ok(out)
}

/// Number of Lyndon words of lengths `1..=depth` over `d` letters, i.e. the dimension of the
/// free Lie algebra truncated at `depth` (Witt's formula), which is the log-signature length.
pub fn logsig_length(d: usize, depth: usize) -> Result<usize, SigError> {
    crate::layout::sig_length(d, depth)?;
    let mut total = 0usize;
    for m in 1..=depth {
        // (1/m) * sum_{e | m} mu(m/e) d^e
        let mut s: i128 = 0;
        for e in 1..=m {
            if m % e == 0 {
                s += mobius(m / e) as i128 * (d as i128).pow(e as u32);
            }
        }
        total += (s / m as i128) as usize;
    }
    Ok(total)
}

fn mobius(mut n: usize) -> i64 {
    let mut r = 1;
    let mut p = 2;
    while p * p <= n {
        if n.is_multiple_of(p) {
            n /= p;
            if n.is_multiple_of(p) {
                return 0;
            }
            r = -r;
        }
        p += 1;
    }
    if n > 1 {
        r = -r;
    }
    r
}

/// Index of a word within its level (base-`d` number, first letter most significant).
pub(crate) fn word_index(w: &[usize], d: usize) -> usize {
    w.iter().fold(0, |acc, &c| acc * d + c)
}

/// True if `w` is a Lyndon word (strictly smaller than each of its proper rotations).
fn is_lyndon(w: &[usize]) -> bool {
    let n = w.len();
    (1..n).all(|i| {
        let rot = w[i..].iter().chain(&w[..i]);
        w.iter().lt(rot)
    })
}

/// Standard factorisation `w = u v` of a Lyndon word of length >= 2: `v` is its longest proper
/// suffix that is a Lyndon word. Returns the split point.
pub(crate) fn standard_split(w: &[usize]) -> usize {
    (1..w.len())
        .find(|&i| is_lyndon(&w[i..]))
        .expect("a suffix of length 1 is Lyndon")
}

/// A homogeneous polynomial of level `m`: (index within the level, coefficient), sorted by
/// index, no zero coefficients.
pub(crate) type Sparse = Vec<(usize, f64)>;

/// Expansion of the standard bracketing `P_w` of each Lyndon word in `words` (in the same
/// order), where `P_a = a` for a letter and `P_w = P_u P_v - P_v P_u` for `w = u v`.
pub(crate) fn bracket_expansions(words: &[Vec<usize>], d: usize) -> Vec<Sparse> {
    use std::collections::HashMap;
    let mut memo: HashMap<Vec<usize>, Sparse> = HashMap::new();
    let mut out = Vec::with_capacity(words.len());
    for w in words {
        let e = expand(w, d, &mut memo);
        out.push(e);
    }
    out
}

fn expand(
    w: &[usize],
    d: usize,
    memo: &mut std::collections::HashMap<Vec<usize>, Sparse>,
) -> Sparse {
    if let Some(e) = memo.get(w) {
        return e.clone();
    }
    let e = if w.len() == 1 {
        vec![(w[0], 1.0)]
    } else {
        let s = standard_split(w);
        let pu = expand(&w[..s], d, memo);
        let pv = expand(&w[s..], d, memo);
        let su = d.pow(s as u32);
        let sv = d.pow((w.len() - s) as u32);
        let mut terms: Vec<(usize, f64)> = Vec::with_capacity(2 * pu.len() * pv.len());
        for &(a, ca) in &pu {
            for &(b, cb) in &pv {
                terms.push((a * sv + b, ca * cb));
                terms.push((b * su + a, -ca * cb));
            }
        }
        terms.sort_by_key(|t| t.0);
        let mut merged: Sparse = Vec::with_capacity(terms.len());
        for (i, c) in terms {
            match merged.last_mut() {
                Some(last) if last.0 == i => last.1 += c,
                _ => merged.push((i, c)),
            }
        }
        merged.retain(|t| t.1 != 0.0);
        merged
    };
    memo.insert(w.to_vec(), e.clone());
    e
}
