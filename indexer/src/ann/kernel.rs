//! The two machine-level pieces of the packed graph search: an inner product compiled for the
//! CPU it runs on, and a cache prefetch.
//!
//! A graph search is latency-bound: each hop reads a node's vector from memory, and a distance
//! summed in few lanes waits on its own additions. hnswlib compiles for the build machine
//! (`-march=native`); a Rust binary targets baseline x86-64 (SSE2), so the wide kernel is chosen
//! at run time, once per call through a cached CPU-feature check. These are the only `unsafe`
//! lines of the indexer, each with the reason it is sound.

/// The inner product of two equally long slices (the caller checks the lengths).
#[inline]
pub(super) fn inner_product(a: &[f32], b: &[f32]) -> f32 {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma") {
        // SAFETY: the function needs AVX2 and FMA, and the CPU has both (checked just above).
        #[allow(unsafe_code)]
        return unsafe { inner_product_avx2_fma(a, b) };
    }
    portable(a, b)
}

/// Four AVX registers of eight lanes, each product added in one rounding; the slices are read
/// as they lie (no alignment asked).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
fn inner_product_avx2_fma(a: &[f32], b: &[f32]) -> f32 {
    use std::arch::x86_64::{__m256, _mm256_add_ps, _mm256_fmadd_ps, _mm256_setzero_ps};
    let (ca, ra) = a.as_chunks::<8>();
    let (cb, rb) = b.as_chunks::<8>();
    let mut acc = [_mm256_setzero_ps(); 4];
    let (qa, pa) = ca.as_chunks::<4>();
    let (qb, pb) = cb.as_chunks::<4>();
    for (x, y) in qa.iter().zip(qb) {
        for k in 0..4 {
            let (x, y): (__m256, __m256) = (bytemuck::cast(x[k]), bytemuck::cast(y[k]));
            acc[k] = _mm256_fmadd_ps(x, y, acc[k]);
        }
    }
    for (k, (x, y)) in pa.iter().zip(pb).enumerate() {
        let (x, y): (__m256, __m256) = (bytemuck::cast(*x), bytemuck::cast(*y));
        acc[k] = _mm256_fmadd_ps(x, y, acc[k]);
    }
    let total = _mm256_add_ps(_mm256_add_ps(acc[0], acc[1]), _mm256_add_ps(acc[2], acc[3]));
    let lanes: [f32; 8] = bytemuck::cast(total);
    let mut sum: f32 = lanes.iter().sum();
    for (x, y) in ra.iter().zip(rb) {
        sum += x * y;
    }
    sum
}

/// Sixteen independent lanes (four SSE registers), so that no addition waits on the one before.
#[inline(always)]
fn portable(a: &[f32], b: &[f32]) -> f32 {
    super::exact::lane_sum::<16>(a, b)
}

/// Asks the cache for the line holding the start of `words`, to be read soon.
#[inline(always)]
pub(super) fn prefetch<T>(words: &[T]) {
    #[cfg(target_arch = "x86_64")]
    // SAFETY: a prefetch is a hint that never faults and changes no memory; the pointer comes
    // from a live slice. SSE, which the instruction needs, is part of every x86-64 CPU.
    #[allow(unsafe_code)]
    unsafe {
        std::arch::x86_64::_mm_prefetch::<{ std::arch::x86_64::_MM_HINT_T0 }>(words.as_ptr().cast());
    }
    #[cfg(not(target_arch = "x86_64"))]
    let _ = words;
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_kernel_sums_the_products() {
        for len in [0, 1, 7, 8, 31, 32, 33, 40, 384, 445] {
            let a: Vec<f32> = (0..len).map(|i| ((i * 7) % 13) as f32 * 0.25 - 1.0).collect();
            let b: Vec<f32> = (0..len).map(|i| ((i * 5) % 11) as f32 * 0.125 - 0.5).collect();
            let plain: f64 = a.iter().zip(&b).map(|(x, y)| *x as f64 * *y as f64).sum();
            let mut kernels = vec![("chosen", inner_product(&a, &b)), ("portable", portable(&a, &b))];
            #[cfg(target_arch = "x86_64")]
            if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma") {
                #[allow(unsafe_code)]
                // SAFETY: checked just above.
                kernels.push(("avx2", unsafe { inner_product_avx2_fma(&a, &b) }));
            }
            for (name, got) in kernels {
                assert!(
                    (got as f64 - plain).abs() < 1e-4 * (1.0 + plain.abs()),
                    "{name}, {len}: {got} vs {plain}"
                );
            }
        }
        assert_eq!(inner_product(&[1.0, 2.0, 3.0], &[4.0, 5.0, 6.0]), 32.0);
        prefetch(&[1, 2, 3]);
        prefetch::<u32>(&[]);
    }
}
