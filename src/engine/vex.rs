//! The force loops and the integration passes compiled twice: for baseline x86-64 (SSE2) and, chosen once at
//! run time where the machine has AVX, with `#[target_feature(enable = "avx")]`. The second copy runs the
//! same operations in VEX encoding, whose three-operand forms drop most of the register copies the
//! two-operand SSE code needs (the contact kernel is bound by its instruction count, docs/SPEED.md, "Session
//! 10"), and whose 256-bit registers hold four grains of an integration pass where SSE2 holds two
//! (`step::GROUP`).
//! Same bits: no multiply-add is formed (`fma` stays off, and Rust never contracts a product and a sum),
//! and square root and division are the IEEE ones in both encodings.

/// A loop that [`run`] compiles twice. Its `run` must be `#[inline(always)]`, so that the whole loop is
/// compiled into each copy.
pub(crate) trait Body {
    /// What the loop returns.
    type Out;
    /// The loop.
    fn run(self) -> Self::Out;
}

/// Runs `body`, compiled with AVX where this machine has it.
#[inline(always)]
pub(crate) fn run<B: Body>(body: B) -> B::Out {
    #[cfg(target_arch = "x86_64")]
    if available() {
        // SAFETY: the machine has AVX (`available`).
        return unsafe { with_avx(body) };
    }
    body.run()
}

/// `body` inside a function compiled with AVX.
///
/// # Safety
/// The machine must have AVX.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx")]
unsafe fn with_avx<B: Body>(body: B) -> B::Out {
    body.run()
}

/// Whether this machine has AVX (detected once).
#[cfg(target_arch = "x86_64")]
fn available() -> bool {
    static AVX: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
    #[cfg(test)]
    if SSE_ONLY.load(std::sync::atomic::Ordering::Relaxed) {
        return false;
    }
    *AVX.get_or_init(|| std::is_x86_feature_detected!("avx"))
}

/// Tests: every thread runs the SSE copies even where AVX is there. Set by one test only; either copy gives
/// the same bits, so the tests running meanwhile are not affected.
#[cfg(all(test, target_arch = "x86_64"))]
pub(crate) static SSE_ONLY: std::sync::atomic::AtomicBool =
    std::sync::atomic::AtomicBool::new(false);
