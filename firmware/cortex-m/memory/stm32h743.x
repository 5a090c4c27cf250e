/* STM32H743xI (Cortex-M7 with double-precision FPU, 480 MHz in VOS0).
 * Source: ST RM0433 (STM32H742/743/750/753 reference manual) §2.3.2 "Memory map and
 * register boundary addresses" and §4 "Embedded flash memory": flash 2 MiB at 0x0800_0000
 * (two 1 MiB banks), DTCM-RAM 128 KiB at 0x2000_0000 (zero wait state, CPU only),
 * ITCM-RAM 64 KiB at 0x0000_0000, AXI SRAM 512 KiB at 0x2400_0000 (D1 domain, enabled at
 * reset); and the DS12110 datasheet, "Memory map".
 *
 * Statics (the ≈ 98 KB node with its controller, built in place) in AXI SRAM, the stack in
 * DTCM (zero wait state): it peaks below 16 KB (docs/deploy.md). The board firmware
 * (firmware/nucleo-h743) has its own memory.x; this one is the benchmark image's. */
MEMORY
{
  FLASH : ORIGIN = 0x08000000, LENGTH = 2048K - 128K
  /* The key (firmware/cortex-m/src/key.rs): bank 2 sector 7, an erase sector of its own. */
  KEY   : ORIGIN = 0x081E0000, LENGTH = 128K
  DTCM  : ORIGIN = 0x20000000, LENGTH = 128K
  RAM   : ORIGIN = 0x24000000, LENGTH = 512K
}
_stack_start = ORIGIN(DTCM) + LENGTH(DTCM);
_stack_end = ORIGIN(DTCM);

/* The key's address (firmware/cortex-m/src/key.rs reads it there): no section is linked into
 * KEY, so a firmware image never carries, or overwrites, the key provisioned there. */
__vf_key = ORIGIN(KEY);
