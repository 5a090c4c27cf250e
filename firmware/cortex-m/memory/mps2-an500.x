/* QEMU `-M mps2-an500`: Arm MPS2 FPGA image AN500 (Cortex-M7 with double-precision FPU).
 * Source: QEMU hw/arm/mps2.c (7.2), which gives AN500 the same SSRAM layout as AN385/AN386:
 *   0x00000000 .. 0x003fffff  ZBT SSRAM1 (4 MiB)
 *   0x20000000 .. 0x203fffff  ZBT SSRAM 2&3 (4 MiB)
 * and Arm Application Note AN500 (MPS2 Cortex-M7 FPGA image), "Memory map". */
MEMORY
{
  FLASH : ORIGIN = 0x00000000, LENGTH = 4M - 8K
  /* The boot counter (firmware/cortex-m/src/pil.rs): one 32-bit word the host writes on every
   * start (QEMU `-device loader,addr=<__vf_boot>,data=<n>,data-len=4`), so each start of the
   * PIL image announces a new boot value; the word after it, the PIL link's receive lanes.
   * Nothing is linked here. */
  BOOT  : ORIGIN = 0x003FE000, LENGTH = 4K
  /* The key (firmware/cortex-m/src/key.rs): the last 4 KiB of the code memory. */
  KEY   : ORIGIN = 0x003FF000, LENGTH = 4K
  RAM   : ORIGIN = 0x20000000, LENGTH = 4M
}

/* The key's address (firmware/cortex-m/src/key.rs reads it there): no section is linked into
 * KEY, so a firmware image never carries, or overwrites, the key provisioned there. */
__vf_key = ORIGIN(KEY);
__vf_boot = ORIGIN(BOOT);
__vf_lanes = ORIGIN(BOOT) + 4;
