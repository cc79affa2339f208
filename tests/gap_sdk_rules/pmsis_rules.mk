# Stand-in for the GAP SDK's $(RULES_DIR)/pmsis_rules.mk, used by tests/test_gap_sdk.py: compiles
# every file of the generated Makefile's APP_SRCS with its APP_CFLAGS plus SDK_CFLAGS (the SDK's
# GAP8 header flags, d2d_deploy/gap_sdk.py) and CHECK_CFLAGS, one object each; nothing is linked
# (no GAP toolchain here).
CC = riscv64-unknown-elf-gcc
BUILD ?= build-sdk
OBJS = $(APP_SRCS:%.c=$(BUILD)/%.o)

all: $(OBJS)

$(BUILD)/%.o: %.c
	@mkdir -p $(dir $@)
	$(CC) $(SDK_CFLAGS) $(APP_CFLAGS) $(CHECK_CFLAGS) -c $< -o $@

.PHONY: all
