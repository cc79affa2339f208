/* link.ld -- memory map of the bare-metal GAP8 backend (GVSoC gap8_revc).
 * Everything loadable is in L2 (512 KiB at 0x1c000000): the ROM loads it from flash. Cluster
 * L1 (TCDM, 64 KiB at 0x10000000) is powered off at boot, so nothing there is in a loadable
 * segment: its layout is fixed addresses (d2d_runtime_gvsoc.c), filled at run time. The
 * .d2d_frames section holds the input frames of a verify run; d2d-deploy replaces its
 * contents (objcopy --update-section) without relinking. */
OUTPUT_ARCH(riscv)
ENTRY(_start)
MEMORY
{
  L2 : ORIGIN = 0x1c000000, LENGTH = 0x00080000
}
SECTIONS
{
  .vectors : { KEEP(*(.vectors)) } > L2
  .text : { . = ALIGN(4); *(.text.start) *(.text) *(.text.*) } > L2
  .rodata : { . = ALIGN(4); *(.rodata) *(.rodata.*) *(.srodata*) } > L2
  .d2d_frames : { . = ALIGN(4); KEEP(*(.d2d_frames)) } > L2
  .data : { . = ALIGN(4); *(.data) *(.data.*) *(.sdata) *(.sdata.*) } > L2
  .bss (NOLOAD) : { . = ALIGN(4); __bss_start = .; *(.bss) *(.bss.*) *(.sbss) *(.sbss.*) *(COMMON) . = ALIGN(4); __bss_end = .; } > L2
  .fc_stack (NOLOAD) : { . = ALIGN(16); . += 0x800; __fc_stack_top = .; } > L2
  __l1_start = 0x10000000;
  __l1_end = 0x10010000;
}
