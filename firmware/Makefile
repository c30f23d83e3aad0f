# The ECU step for a Cortex-M4 (thumb, no FPU use), run on QEMU's mps2-an386 by the tests.
#   make -C firmware [BUILD=dir]    ->  $(BUILD)/tireobs_fw.elf, its map and stack-usage files
# gains.c comes from the observer parameters: python3 -m tireobs_can.tools.firmware gains FILE
BUILD ?= build
CORE := ../tireobs_can/core
CC := arm-none-eabi-gcc
PYTHON ?= python3
ARCH := -mcpu=cortex-m4 -mthumb -mfloat-abi=soft
WARN := -Wall -Wextra -Wconversion -Werror
CFLAGS := $(ARCH) -std=c99 -Os -ffreestanding -ffunction-sections -fdata-sections $(WARN) \
          -fstack-usage -I$(CORE) -I.
LDFLAGS := $(ARCH) -nostdlib -T mps2_an386.ld -Wl,--gc-sections -Wl,-Map=$(BUILD)/tireobs_fw.map
OBJS := $(addprefix $(BUILD)/,fxp.o fxp_ecu.o gains.o main.o semihost.o startup.o)
FXP_H := $(CORE)/fxp.h $(CORE)/fxp_abi.h $(CORE)/fxp_ops.h

$(BUILD)/tireobs_fw.elf: $(OBJS) mps2_an386.ld
	$(CC) $(LDFLAGS) -o $@ $(OBJS) -lgcc

$(BUILD)/fxp.o: $(CORE)/fxp.c $(FXP_H) | $(BUILD)
	$(CC) $(CFLAGS) -fcallgraph-info=su -c -o $@ $<
$(BUILD)/fxp_ecu.o: $(CORE)/fxp_ecu.c $(FXP_H) | $(BUILD)
	$(CC) $(CFLAGS) -fcallgraph-info=su -c -o $@ $<
$(BUILD)/gains.c: $(CORE)/fixed.py $(CORE)/params.py $(CORE)/ecu.py ../tireobs_can/dbc/tireobs.dbc | $(BUILD)
	cd .. && $(PYTHON) -m tireobs_can.tools.firmware gains $(abspath $@)
$(BUILD)/gains.o: $(BUILD)/gains.c $(CORE)/fxp.h $(CORE)/fxp_abi.h
	$(CC) $(CFLAGS) -c -o $@ $<
$(BUILD)/%.o: %.c $(CORE)/fxp.h $(CORE)/fxp_abi.h semihost.h | $(BUILD)
	$(CC) $(CFLAGS) -c -o $@ $<
$(BUILD):
	mkdir -p $@

clean:
	rm -rf $(BUILD)
.PHONY: clean
