# shellcheck shell=bash
# The Cortex-M4F bounds CI asserts (docs/deploy.md), in instructions per tick under QEMU
# `-icount shift=0` (deterministic: only a change of code, compiler or QEMU moves them),
# measured with rustc 1.95 / QEMU 7.2. Sourced by scripts/ci-cortex-m.sh (vf-golden's sweep)
# and scripts/pil.sh (every tick of a whole trial on vf-pil), so one bound covers both.

# Teleoperation sweep at 16 experts (`sweep n=16 v=0..5`): 49,720 without a camera frame,
# 59,640 with one; the bounds are 1.6 % / 1.4 % above.
BOUND_16_NOFRAME=${BOUND_16_NOFRAME:-50500}
BOUND_16_FRAME=${BOUND_16_FRAME:-60500}
# The guide variants (firmware/src/sweep.rs: MAX_GUIDES = 8 guides of 64 samples on top of
# every fixture of teleoperation variant 1, and the same in co-manipulation) at 16 experts:
# 58,760 for the steady tick, 90,440 for the worst (a re-acquiring camera frame in the tick
# that re-uploads all eight guides, which projects the end effector onto every rail); the
# bounds are 2.1 % / 1.7 % above.
BOUND_16_GUIDES_NOFRAME=${BOUND_16_GUIDES_NOFRAME:-60000}
BOUND_16_GUIDES_FRAME=${BOUND_16_GUIDES_FRAME:-92000}
# Receiving the 37 signed frames of a 16-expert camera-frame tick: 768,200 (694,960 of it
# AES-CMAC); the bound is 2 % above.
BOUND_16_FRAME_RECEIVE=${BOUND_16_FRAME_RECEIVE:-784000}
# Peak stack of any image, painted and scanned under QEMU.
STACK_BOUND=${STACK_BOUND:-16384}
