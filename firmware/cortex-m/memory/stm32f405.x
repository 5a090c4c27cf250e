/* STM32F405xG (Cortex-M4F, 168 MHz), e.g. STM32F405RGT6.
 * Source: ST RM0090 (STM32F405/415/407/417 reference manual) §2.3 "Memory map" and §3.3
 * "Flash memory organization" (main memory 1 MiB at 0x0800_0000, sectors 0–11), and the
 * DS8626 datasheet, Figure "Memory map": SRAM1 112 KiB at 0x2000_0000 followed by SRAM2
 * 16 KiB at 0x2001_C000 (one contiguous 128 KiB), CCM data RAM 64 KiB at 0x1000_0000
 * (CPU data bus only: no DMA, no instruction fetch).
 *
 * Statics (.data/.bss: the ≈ 98 KB node with its controller, built in place) in SRAM, the
 * stack in CCM: the stack peaks below 16 KB (docs/deploy.md, painted under QEMU on the
 * mps2-an386 image of the same code), and CCM is CPU-only, which suits a stack. */
MEMORY
{
  FLASH : ORIGIN = 0x08000000, LENGTH = 1024K - 128K
  /* The key (firmware/cortex-m/src/key.rs): sector 11, an erase sector of its own. */
  KEY   : ORIGIN = 0x080E0000, LENGTH = 128K
  CCM   : ORIGIN = 0x10000000, LENGTH = 64K
  RAM   : ORIGIN = 0x20000000, LENGTH = 128K
}
/* Uninitialised statics a build puts in CCM (`.ccmdata`: vf-nopanic's mailboxes, which its
 * node and buffers leave no room for in SRAM); the stack takes the rest of CCM above them. */
SECTIONS
{
  .ccmdata (NOLOAD) : ALIGN(8)
  {
    *(.ccmdata .ccmdata.*);
    . = ALIGN(8);
  } > CCM
} INSERT AFTER .uninit;
_stack_start = ORIGIN(CCM) + LENGTH(CCM);
_stack_end = ADDR(.ccmdata) + SIZEOF(.ccmdata);

/* The key's address (firmware/cortex-m/src/key.rs reads it there): no section is linked into
 * KEY, so a firmware image never carries, or overwrites, the key provisioned there. */
__vf_key = ORIGIN(KEY);
