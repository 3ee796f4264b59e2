//! What the processor can do, found at run time: the kernels of the shell factorisation and of the lane CG
//! compile for AVX2 + FMA where it is there, and fall back to portable code where it is not (CI machines vary).

/// Proof that the processor has AVX2 and FMA: a zero-sized token that only runtime detection makes.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Avx2Fma(());

impl Avx2Fma {
    /// The token, if this processor has both features.
    pub(crate) fn detect() -> Option<Self> {
        #[cfg(target_arch = "x86_64")]
        if std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma") {
            return Some(Self(()));
        }
        None
    }
}
