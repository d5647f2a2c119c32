# Glove firmware for QEMU's mps2-an385 (Cortex-M3), with Debian's gcc-arm-none-eabi.
#   make -C firmware/glove            -> build/glove_mps2.elf
#   make -C firmware/glove run-qemu   -> boot it; UART0 (the link) on a pty, PWM report on stdout
# The ESP32 sketch glove.ino shares glove_core.c and glove_protocol.c (Arduino IDE builds it).
CC := arm-none-eabi-gcc
QEMU := qemu-system-arm
BUILD ?= build
CFLAGS := -mcpu=cortex-m3 -mthumb -std=c99 -O2 -g -ffreestanding -fno-builtin \
  -fno-tree-loop-distribute-patterns -ffunction-sections -fdata-sections \
  -Wall -Wextra -Werror -pedantic
LDFLAGS := -nostdlib -T mps2/mps2_an385.ld -Wl,--gc-sections
SRCS := glove_protocol.c glove_core.c mps2/board.c mps2/startup.c

.PHONY: all run-qemu clean

all: $(BUILD)/glove_mps2.elf

$(BUILD)/glove_mps2.elf: $(SRCS) glove_protocol.h glove_core.h mps2/mps2_an385.ld
	@mkdir -p $(BUILD)
	$(CC) $(CFLAGS) $(LDFLAGS) -o $@ $(SRCS) -lgcc

run-qemu: $(BUILD)/glove_mps2.elf
	$(QEMU) -M mps2-an385 -nographic -monitor none -serial pty -serial stdio -kernel $<

clean:
	rm -rf $(BUILD)
