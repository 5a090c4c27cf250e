//! SysTick cost measurement and the painted-stack scan, shared by the images that run under
//! QEMU (`vf-golden`, `vf-pil`). Under `-icount shift=0` the SysTick on the 25 MHz
//! processor clock advances once per 40 instructions; `calibrate` measures that ratio.

use core::sync::atomic::{Ordering, compiler_fence};

use cortex_m::peripheral::SYST;

/// The SysTick counter is 24 bits wide.
pub const SYST_MASK: u32 = 0x00FF_FFFF;
/// `nop`s of [`calibrate`] (the literal in its `asm!` must match).
pub const CALIBRATION_NOPS: u32 = 4000;
/// cortex-m-rt's `paint-stack` word.
pub const PAINT: u32 = 0xCCCC_CCCC;

unsafe extern "C" {
    static _stack_start: u32;
    static _stack_end: u32;
}

/// SysTick counts since `start` (it counts down and wraps at 2^24).
#[inline(always)]
pub fn elapsed(start: u32) -> u32 {
    start.wrapping_sub(SYST::get_current()) & SYST_MASK
}

/// SysTick counts of `f`, with compiler fences so no work moves across the reads, and its
/// result kept (`black_box`) so the work is not optimised away.
#[inline(always)]
pub fn counts<R>(f: impl FnOnce() -> R) -> (u32, R) {
    compiler_fence(Ordering::SeqCst);
    let t0 = SYST::get_current();
    compiler_fence(Ordering::SeqCst);
    let r = core::hint::black_box(f());
    compiler_fence(Ordering::SeqCst);
    let d = elapsed(t0);
    compiler_fence(Ordering::SeqCst);
    (d, r)
}

/// SysTick counts of [`CALIBRATION_NOPS`] `nop`s: instructions per count = nops / counts.
pub fn calibrate() -> u32 {
    let (c, ()) = counts(|| {
        // SAFETY: nops only.
        unsafe { core::arch::asm!(".rept 4000", "nop", ".endr", options(nomem, nostack)) }
    });
    c
}

/// The stack region of the linker script: (bottom, top).
pub fn stack_region() -> (usize, usize) {
    (
        &raw const _stack_end as usize,
        &raw const _stack_start as usize,
    )
}

/// The stack's deepest point since it was last painted: (bytes used, region size). The lowest
/// word below the top whose paint was overwritten.
pub fn stack_high_water() -> (u32, u32) {
    let (bottom, top) = stack_region();
    let mut p = bottom;
    while p < top {
        // SAFETY: [bottom, top) is the stack region of the linker script, word aligned
        // (cortex-m-rt asserts it); reading it has no side effects.
        let v = unsafe { core::ptr::read_volatile(p as *const u32) };
        if v != PAINT {
            break;
        }
        p += 4;
    }
    ((top - p) as u32, (top - bottom) as u32)
}
