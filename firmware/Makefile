# Firmware of the AT89C52 mini-robot: `make` builds build/robot.ihx with SDCC (mcs51, small model) and
# prints the size report; `make release` also copies it to robot.ihx (the committed image).
# BUILD=<dir> builds elsewhere (the reproducibility test builds into a temp dir).

SDCC ?= sdcc
BUILD ?= build
PYTHON ?= python3

SRCS := main.c commands.c uart.c proto.c agent.c qlearn.c explore.c fixmath.c motors.c eeprom.c policy.c stats.c
RELS := $(addprefix $(BUILD)/,$(SRCS:.c=.rel))
HEADERS := $(wildcard include/*.h)

# Code: 8 KB on chip. Internal RAM: 256 bytes. External SRAM: 32 KB; the Q table sits at 0x0000
# (absolute), the linker's XSEG from 0x1900 (after the 6400-byte policy image) and ends at 0x46FF, below
# LOAD's staging buffer (policy.h LOAD_STAGING_ADDR, 0x4700..0x5FFF), the page-aligned tables of explore.h
# (0x6000..0x7EFF) and the reset-cause mailbox (0x7FFF).
# zero warnings: --Werror (WERROR= builds a deliberately broken copy whose planted line leaves dead code,
# tests/test_scenarios_replay.py)
WERROR ?= --Werror
CFLAGS := -mmcs51 --model-small --std-c11 -Iinclude --opt-code-size --fomit-frame-pointer $(WERROR)
XSEG_LOC := 0x1900
XSEG_SIZE := 0x2E00
LDFLAGS := --code-size 8192 --iram-size 256 --xram-loc $(XSEG_LOC) --xram-size $(XSEG_SIZE)

.PHONY: all release clean size check-sdcc contract

all: check-sdcc contract $(BUILD)/robot.ihx size

# the assembly's contract with SDCC (nooverlay, callee_saves and the registers saved): tools/asm_contract.py
contract:
	@$(PYTHON) tools/asm_contract.py .

check-sdcc:
	@command -v $(SDCC) >/dev/null 2>&1 || { \
	  if [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null; then \
	    echo "sdcc missing: installing the Debian package sdcc"; \
	    apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq sdcc >/dev/null; \
	  else \
	    echo "sdcc not found: install it with 'sudo apt-get install sdcc' (Debian/Ubuntu package sdcc, 4.2)"; \
	    exit 2; \
	  fi; }

$(BUILD):
	mkdir -p $(BUILD)

include/exp_table.h: tools/gen_tables.py
	$(PYTHON) tools/gen_tables.py $@

$(BUILD)/%.rel: src/%.c $(HEADERS) include/exp_table.h Makefile | $(BUILD)
	cd $(BUILD) && $(SDCC) $(CFLAGS:-Iinclude=-I$(CURDIR)/include) -c $(CURDIR)/src/$*.c -o $*.rel

$(BUILD)/robot.ihx: $(RELS)
	cd $(BUILD) && $(SDCC) $(CFLAGS:-Iinclude=-I$(CURDIR)/include) $(LDFLAGS) $(notdir $(RELS)) -o robot.ihx

size: $(BUILD)/robot.ihx
	@$(PYTHON) tools/size_report.py $(BUILD)/robot

release: all
	cp $(BUILD)/robot.ihx robot.ihx

clean:
	rm -rf $(BUILD)
