# teleop_drake arm firmware (Arduino Uno / ATmega328P) and host test of the shared frame codec.
#
#   make -C hardware/firmware host-test   # gcc: build test_codec_host, run it on ../test_vectors.txt
#   make -C hardware/firmware firmware-host-test  # g++: firmware.cpp against host mocks (watchdog...)
#   make -C hardware/firmware firmware    # avr-gcc + Debian arduino-core-avr: build/firmware.hex
#   make -C hardware/firmware check       # both, and a flash/RAM size check of the ELF
#   make -C hardware/firmware flash PORT=/dev/ttyACM0   # avrdude; FLASH_BAUD=57600 for old bootloaders
#   make -C hardware/firmware harness     # gcc + libsimavr: build/simavr_harness (firmware in the loop)
#   make -C hardware/firmware sim         # firmware.elf and the harness
#
# BUILD=dir puts all outputs elsewhere (the tests use a temporary directory).

ARDUINO_DIR ?= /usr/share/arduino/hardware/arduino/avr
BUILD ?= build
MCU ?= atmega328p
F_CPU ?= 16000000L
PORT ?= /dev/ttyACM0
VECTORS ?= ../test_vectors.txt

CC ?= cc
HOST_CFLAGS ?= -std=c99 -D_POSIX_C_SOURCE=200809L -O2 -Wall -Wextra -Werror -pedantic

AVR_CC = avr-gcc
AVR_CXX = avr-g++
AVR_OBJCOPY = avr-objcopy
AVR_SIZE = avr-size
CORE = $(ARDUINO_DIR)/cores/arduino
VARIANT = $(ARDUINO_DIR)/variants/standard
WIRE = $(ARDUINO_DIR)/libraries/Wire/src
INCLUDES = -I. -I$(CORE) -I$(VARIANT) -I$(WIRE) -I$(WIRE)/utility
DEFS = -mmcu=$(MCU) -DF_CPU=$(F_CPU) -DARDUINO=10807 -DARDUINO_AVR_UNO -DARDUINO_ARCH_AVR
AVR_CFLAGS = -Os -g -std=gnu11 -ffunction-sections -fdata-sections $(DEFS) $(INCLUDES)
AVR_CXXFLAGS = -Os -g -std=gnu++11 -fpermissive -fno-exceptions -ffunction-sections -fdata-sections \
               -fno-threadsafe-statics $(DEFS) $(INCLUDES)
# our own sources are compiled with warnings on
OWN_WARN = -Wall -Wextra
AVR_LDFLAGS = -Os -mmcu=$(MCU) -Wl,--gc-sections

CORE_C = $(wildcard $(CORE)/*.c) $(WIRE)/utility/twi.c
CORE_CXX = $(wildcard $(CORE)/*.cpp) $(WIRE)/Wire.cpp
CORE_S = $(wildcard $(CORE)/*.S)
CORE_OBJ = $(patsubst %,$(BUILD)/core/%.o,$(notdir $(CORE_C) $(CORE_CXX) $(CORE_S)))

vpath %.c $(CORE) $(WIRE)/utility
vpath %.cpp $(CORE) $(WIRE)
vpath %.S $(CORE)

.PHONY: all host-test firmware-host-test firmware check size flash clean harness sim

all: check

# ---- host build of the codec -------------------------------------------------------------
$(BUILD)/test_codec_host: frame_codec.c frame_codec.h test_codec_host.c | $(BUILD)
	$(CC) $(HOST_CFLAGS) frame_codec.c test_codec_host.c -o $@

host-test: $(BUILD)/test_codec_host
	$(BUILD)/test_codec_host $(VECTORS)

# firmware.cpp's logic on the host, against host_mock/ (clock, UART, pins, fake MPU6050s)
CXX_HOST ?= c++
$(BUILD)/frame_codec_host.o: frame_codec.c frame_codec.h | $(BUILD)
	$(CC) $(HOST_CFLAGS) -c frame_codec.c -o $@

$(BUILD)/test_firmware_host: firmware.cpp test_firmware_host.cpp host_mock/mock.cpp host_mock/Arduino.h \
		host_mock/Wire.h host_mock/avr/wdt.h host_mock/avr/eeprom.h $(BUILD)/frame_codec_host.o | $(BUILD)
	$(CXX_HOST) -std=c++11 -O1 -Wall -Wextra -Ihost_mock -I. firmware.cpp test_firmware_host.cpp \
		host_mock/mock.cpp $(BUILD)/frame_codec_host.o -o $@

firmware-host-test: $(BUILD)/test_firmware_host
	$(BUILD)/test_firmware_host

# ---- firmware ------------------------------------------------------------------------------
$(BUILD) $(BUILD)/core:
	mkdir -p $@

$(BUILD)/core/%.c.o: %.c | $(BUILD)/core
	$(AVR_CC) -c -w $(AVR_CFLAGS) $< -o $@

# Debian's core with avr-gcc 5.4 lacks DECIMAL_DIG in C++ mode (WString.cpp); AVR double is 32-bit.
$(BUILD)/core/%.cpp.o: %.cpp | $(BUILD)/core
	$(AVR_CXX) -c -w $(AVR_CXXFLAGS) -DDECIMAL_DIG=9 $< -o $@

$(BUILD)/core/%.S.o: %.S | $(BUILD)/core
	$(AVR_CC) -c -x assembler-with-cpp $(DEFS) $(INCLUDES) $< -o $@

$(BUILD)/core.a: $(CORE_OBJ)
	avr-ar rcs $@ $^

$(BUILD)/frame_codec.o: frame_codec.c frame_codec.h | $(BUILD)
	$(AVR_CC) -c $(AVR_CFLAGS) $(OWN_WARN) -Werror -pedantic frame_codec.c -o $@

$(BUILD)/firmware.o: firmware.cpp frame_codec.h | $(BUILD)
	$(AVR_CXX) -c $(AVR_CXXFLAGS) $(OWN_WARN) firmware.cpp -o $@

$(BUILD)/firmware.elf: $(BUILD)/firmware.o $(BUILD)/frame_codec.o $(BUILD)/core.a
	$(AVR_CXX) $(AVR_LDFLAGS) $(BUILD)/firmware.o $(BUILD)/frame_codec.o $(BUILD)/core.a -lm -o $@

$(BUILD)/firmware.hex: $(BUILD)/firmware.elf
	$(AVR_OBJCOPY) -O ihex -R .eeprom $< $@

firmware: $(BUILD)/firmware.hex

# Uno: 32256 bytes of flash for the sketch (bootloader takes 512), 2048 bytes of SRAM;
# keep 512 bytes of SRAM free for the stack.
size: $(BUILD)/firmware.elf
	@$(AVR_SIZE) -A $< | awk '/^\.text|^\.data|^\.bss/ {s[$$1]=$$2} END { \
	  flash = s[".text"] + s[".data"]; ram = s[".data"] + s[".bss"]; \
	  printf "firmware: flash %d / 32256 bytes, static RAM %d / 2048 bytes\n", flash, ram; \
	  if (flash > 32256 || ram > 1536) { print "firmware too large"; exit 1 } }'

check: host-test firmware-host-test firmware size

# ---- firmware in the loop: ../simavr/harness.c on Debian's libsimavr (libsimavr-dev, libelf-dev)
SIMAVR_CFLAGS ?= $(shell pkg-config --cflags simavr 2>/dev/null || echo -I/usr/include/simavr)
SIMAVR_LIBS ?= $(shell pkg-config --libs simavr 2>/dev/null || echo -lsimavr) -lelf -lutil -lm
$(BUILD)/simavr_harness: ../simavr/harness.c | $(BUILD)
	$(CC) -std=c99 -O2 -Wall -Wextra -Werror $(SIMAVR_CFLAGS) $< -o $@ $(SIMAVR_LIBS)

harness: $(BUILD)/simavr_harness

sim: $(BUILD)/firmware.elf $(BUILD)/simavr_harness

# avrdude (Debian package avrdude) through the board's bootloader: Optiboot at 115200 baud (Uno R3
# and later); FLASH_BAUD=57600 for boards with the older ATmegaBOOT bootloader (Duemilanove, early
# Nano clones).  AVRDUDE_FLAGS=-n: a dry run (sync, signature, hex parsed; nothing written), e.g.
# against hardware/flash/stk500_stub.py.
FLASH_BAUD ?= 115200
AVRDUDE_FLAGS ?=
flash: $(BUILD)/firmware.hex
	@command -v avrdude >/dev/null || { echo "make flash needs avrdude: apt-get install avrdude"; exit 1; }
	avrdude $(AVRDUDE_FLAGS) -p $(MCU) -c arduino -P $(PORT) -b $(FLASH_BAUD) -U flash:w:$<:i

clean:
	rm -rf $(BUILD)
