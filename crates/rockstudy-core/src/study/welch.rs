//! Welch PSD estimate (Hann window, 50 % overlap), one-sided per rad/s, by a real FFT.

use std::f64::consts::PI;

use realfft::RealFftPlanner;

/// Welch PSD of `series` (each sampled at step `dt`): Hann-windowed segments of `seg`
/// samples, hop `seg / 2`, each with its own mean removed, averaged over every full segment
/// of every series. Returns the PSD, one-sided per rad/s, at bins k = 1..=`kmax` of
/// 1/(seg·dt) Hz, and the number of segments averaged.
///
/// A bin past the Nyquist one is read from its alias (|X_k|² = |X_{seg−k}|² for a real
/// series), as a direct DFT at that k would give.
pub(crate) fn welch<'a>(
    series: impl IntoIterator<Item = &'a [f64]>,
    seg: usize,
    dt: f64,
    kmax: usize,
) -> (Vec<f64>, usize) {
    let mut acc = vec![0.0; kmax];
    if seg == 0 {
        return (acc, 0);
    }
    let hop = (seg / 2).max(1);
    let window = hann(seg);
    let u: f64 = window.iter().map(|w| w * w).sum();
    let fft = RealFftPlanner::<f64>::new().plan_fft_forward(seg);
    let mut input = fft.make_input_vec();
    let mut spectrum = fft.make_output_vec();
    let mut scratch = fft.make_scratch_vec();
    let bin = |k: usize| {
        let k = k % seg;
        k.min(seg - k)
    };
    let mut segments = 0usize;
    for x in series {
        let mut start = 0;
        while start + seg <= x.len() {
            let s = &x[start..start + seg];
            let m = s.iter().sum::<f64>() / seg as f64;
            for ((i, v), w) in input.iter_mut().zip(s).zip(&window) {
                *i = (v - m) * w;
            }
            fft.process_with_scratch(&mut input, &mut spectrum, &mut scratch)
                .expect("buffers are the plan's own");
            for (k, a) in (1..=kmax).zip(acc.iter_mut()) {
                // One-sided per Hz: 2 dt |X|² / Σw²; per rad/s: divide by 2π.
                *a += 2.0 * dt * spectrum[bin(k)].norm_sqr() / u / (2.0 * PI);
            }
            segments += 1;
            start += hop;
        }
    }
    let n = segments.max(1) as f64;
    acc.iter_mut().for_each(|a| *a /= n);
    (acc, segments)
}

/// Periodic Hann window of length `n`.
fn hann(n: usize) -> Vec<f64> {
    (0..n)
        .map(|k| 0.5 - 0.5 * (2.0 * PI * k as f64 / n as f64).cos())
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::Rng;

    /// The direct DFT that `welch` replaced (kept as the reference).
    fn naive(series: &[Vec<f64>], seg: usize, dt: f64, kmax: usize) -> (Vec<f64>, usize) {
        let hop = (seg / 2).max(1);
        let window = hann(seg);
        let u: f64 = window.iter().map(|w| w * w).sum();
        let mut acc = vec![0.0; kmax + 1];
        let mut segments = 0usize;
        for r in series {
            let mut start = 0;
            while start + seg <= r.len() {
                let x = &r[start..start + seg];
                let m = x.iter().sum::<f64>() / seg as f64;
                for (k, a) in acc.iter_mut().enumerate().skip(1) {
                    let (mut re, mut im) = (0.0, 0.0);
                    let dphi = -2.0 * PI * k as f64 / seg as f64;
                    for (j, xv) in x.iter().enumerate() {
                        let (s, c) = (dphi * j as f64).sin_cos();
                        let v = (xv - m) * window[j];
                        re += v * c;
                        im += v * s;
                    }
                    *a += 2.0 * dt * (re * re + im * im) / u / (2.0 * PI);
                }
                segments += 1;
                start += hop;
            }
        }
        let mc = acc[1..]
            .iter()
            .map(|a| a / segments.max(1) as f64)
            .collect();
        (mc, segments)
    }

    /// A lightly damped AR(2) series (a narrow-band peak, like θc) plus white noise.
    fn series(rng: &mut Rng, n: usize) -> Vec<f64> {
        let (mut y1, mut y2) = (0.0, 0.0);
        (0..n)
            .map(|_| {
                let y = 1.8 * y1 - 0.95 * y2 + rng.normal();
                (y2, y1) = (y1, y);
                y + 0.3 + 0.1 * rng.normal()
            })
            .collect()
    }

    #[test]
    fn the_fft_agrees_with_the_direct_dft() {
        let mut rng = Rng::new(7);
        let data: Vec<Vec<f64>> = vec![series(&mut rng, 2_345), series(&mut rng, 1_000)];
        // 250 and 1000 samples are the lengths of 5 s and 20 s segments at 20 ms; 97 is a
        // prime (Bluestein's path); the largest kmax reads bins past Nyquist.
        for (seg, kmax) in [(250, 62), (1000, 250), (97, 150), (64, 16)] {
            let (fast, n_fast) = welch(data.iter().map(Vec::as_slice), seg, 0.02, kmax);
            let (slow, n_slow) = naive(&data, seg, 0.02, kmax);
            assert_eq!(n_fast, n_slow);
            assert_eq!(fast.len(), kmax);
            for (k, (a, b)) in fast.iter().zip(&slow).enumerate() {
                assert!(
                    (a - b).abs() <= 1e-9 * b.abs(),
                    "seg {seg}, bin {}: {a} vs {b}",
                    k + 1
                );
            }
        }
    }

    #[test]
    fn a_series_shorter_than_a_segment_gives_no_segment() {
        let (psd, n) = welch([&[1.0, 2.0, 3.0][..]], 4, 0.02, 2);
        assert_eq!((psd, n), (vec![0.0, 0.0], 0));
    }
}
