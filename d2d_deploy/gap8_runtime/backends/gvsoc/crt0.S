/* crt0.S -- start-up of the bare-metal GAP8 backend (GVSoC gap8_revc; see d2d_gvsoc.h).
 * The FC and the 8 cluster cores all enter here (the ROM jumps to the ELF entry on the FC; the
 * FC gives this same vector table as boot address to the cluster cores). RI5CY (GAP8) starts
 * at (boot address & ~0xff) + 0x80, so the table is 256-byte aligned with `j _start` at +0x80.
 * mhartid (CSR 0xF14) = cluster_id << 5 | core_id; the FC is cluster 32.
 * FC: stack in L2, .bss cleared, d2d_gvsoc_fc_main(). Cluster core i: its stack top is
 * __l1_stack_top(i) = L1 end - D2D_STACK0 - (i - 1) * D2D_STACK (i >= 1; core 0 at the L1
 * end), rounded down to 16 bytes, then d2d_gvsoc_cluster_main(i). A trap ends the simulation
 * with status 0xEE. */
    .section .vectors, "ax"
    .option push
    .option norvc
    .global __vectors
    .align 8
__vectors:
    .rept 32
    j __trap
    .endr
    j _start
    .option pop

    .section .text.start, "ax"
    .global _start
_start:
    csrr  t0, 0xF14
    srli  t1, t0, 5
    andi  t1, t1, 0x3f
    andi  t0, t0, 0x1f
    li    t2, 32
    beq   t1, t2, fc_boot
    /* cluster core t0: sp = L1 end - (t0 ? D2D_STACK0 + (t0 - 1) * D2D_STACK : 0) */
    la    sp, __l1_end
    beqz  t0, 1f
    li    t2, D2D_STACK0
    sub   sp, sp, t2
    addi  t1, t0, -1
    li    t2, D2D_STACK
    mul   t1, t1, t2
    sub   sp, sp, t1
1:  andi  sp, sp, -16
    mv    a0, t0
    call  d2d_gvsoc_cluster_main
2:  wfi
    j 2b

fc_boot:
    la    sp, __fc_stack_top
    la    t0, __bss_start
    la    t1, __bss_end
3:  bgeu  t0, t1, 4f
    sw    zero, 0(t0)
    addi  t0, t0, 4
    j     3b
4:  call  d2d_gvsoc_fc_main
5:  wfi
    j 5b

    .global __trap
__trap:
    li    t0, 0x1A1040A0
    li    a0, 0x800000EE
    sw    a0, 0(t0)
6:  j 6b
