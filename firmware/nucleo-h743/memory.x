/* STM32H743ZI on a Nucleo-H743ZI (vf-nucleo-h743). Cortex-M7, double-precision FPU.
 * Source: ST RM0433 rev 8, §2.3.2 "Memory map and register boundary addresses" and §4
 * "Embedded flash memory"; DS12110 (STM32H743xI datasheet) "Memory map". Same chip as
 * firmware/cortex-m/memory/stm32h743.x, but this image's own layout:
 *
 *   FLASH   2 MiB at 0x0800_0000 in two banks of eight 128 KiB sectors, less the last
 *           sector (bank 2 sector 7), which holds the key and nothing else
 *   RAM     DTCM 128 KiB at 0x2000_0000 (0 wait states, CPU only): the stack (flip-link puts
 *           it at the bottom of this region, so an overflow faults instead of running into
 *           the statics), .data, .bss (the queues, executors, defmt's buffer)
 *   AXISRAM 512 KiB at 0x2400_0000 (D1 domain, clocked at reset, behind the M7's caches):
 *           section .axisram (NOLOAD, not zeroed): the node (about 98 KB), built in place
 *           by Node::place
 *   ITCM    64 KiB at 0x0000_0000: not used
 *   SRAM1-3 128 + 128 + 32 KiB at 0x3000_0000 (D2 domain, off at reset): not used
 *   SRAM4   64 KiB at 0x3800_0000 (D3 domain): not used
 *
 * Why the node is not in DTCM: there it would fill 75 % of the region and leave less than
 * the 25 % headroom scripts/board-build.sh demands; the stack (about 10 KB deep since
 * Node::place, see size.txt) takes DTCM's speed instead. */
MEMORY
{
  FLASH   : ORIGIN = 0x08000000, LENGTH = 2048K - 128K
  /* The key (src/target.rs reads __vf_key): an erase sector of its own, provisioned once per
   * device with probe-rs; no section is linked here, so flashing never touches it. */
  KEY     : ORIGIN = 0x081E0000, LENGTH = 128K
  RAM     : ORIGIN = 0x20000000, LENGTH = 128K
  AXISRAM : ORIGIN = 0x24000000, LENGTH = 512K
  ITCM    : ORIGIN = 0x00000000, LENGTH = 64K
  SRAM1   : ORIGIN = 0x30000000, LENGTH = 128K
  SRAM2   : ORIGIN = 0x30020000, LENGTH = 128K
  SRAM3   : ORIGIN = 0x30040000, LENGTH = 32K
  SRAM4   : ORIGIN = 0x38000000, LENGTH = 64K
}

__vf_key = ORIGIN(KEY);

SECTIONS
{
  .axisram (NOLOAD) : ALIGN(8)
  {
    *(.axisram .axisram.*);
    . = ALIGN(8);
  } > AXISRAM
}
/* After cortex-m-rt sets _stack_end (the end of .uninit in RAM), so that it stays in RAM. */
INSERT BEFORE .got;
