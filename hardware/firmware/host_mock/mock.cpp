/* Implementation of the host mocks (Arduino.h, Wire.h, avr/wdt.h). */
#include "Arduino.h"
#include "Wire.h"

#include <string.h>

unsigned long mock_us;
int mock_tx_room = 63;
uint8_t mock_pin_digital[32];
int mock_pin_pwm[32];
unsigned long mock_baud;
int mock_wdt_enabled;
unsigned long mock_wdt_resets;
uint8_t mock_eeprom[1024];   /* the test erases it (0xFF) before setup() */
unsigned long mock_eeprom_writes;
uint8_t mock_imu_regs[2][128];
bool mock_imu_present[2] = {true, true};

static uint8_t rx[4096];
static size_t rx_head, rx_tail;
static uint8_t tx[65536];
static size_t tx_len;

HardwareSerial Serial;
TwoWire Wire;

void pinMode(uint8_t, uint8_t) {}
void digitalWrite(uint8_t pin, uint8_t v) { mock_pin_digital[pin] = v; }
void analogWrite(uint8_t pin, int v) { mock_pin_pwm[pin] = v; }
unsigned long millis(void) { return mock_us / 1000UL; }
unsigned long micros(void) { return mock_us; }

void HardwareSerial::begin(unsigned long baud) { mock_baud = baud; }
int HardwareSerial::available(void) { return (int)(rx_tail - rx_head); }
size_t HardwareSerial::readBytes(uint8_t *buf, size_t n)
{
    size_t k = 0;
    while (k < n && rx_head < rx_tail) buf[k++] = rx[rx_head++];
    return k;
}
size_t HardwareSerial::write(const uint8_t *buf, size_t n)
{
    if (tx_len + n > sizeof tx) n = sizeof tx - tx_len;
    memcpy(tx + tx_len, buf, n);
    tx_len += n;
    return n;
}
int HardwareSerial::availableForWrite(void) { return mock_tx_room; }

void mock_rx_push(const uint8_t *data, size_t n)
{
    if (rx_head == rx_tail) rx_head = rx_tail = 0;
    memcpy(rx + rx_tail, data, n);
    rx_tail += n;
}
size_t mock_tx_take(uint8_t *out, size_t cap)
{
    size_t n = tx_len < cap ? tx_len : cap;
    memcpy(out, tx, n);
    tx_len = 0;
    return n;
}

static int i2c_dev = -1;
static uint8_t i2c_reg;
static int i2c_nbytes;  /* bytes written in the current transmission */
static const uint8_t *i2c_read_ptr;
static int i2c_read_left;

void TwoWire::begin(void) {}
void TwoWire::setClock(uint32_t) {}
void TwoWire::setWireTimeout(uint32_t, bool) {}
void TwoWire::beginTransmission(uint8_t addr)
{
    i2c_dev = (addr == 0x68 || addr == 0x69) ? addr - 0x68 : -1;
    i2c_nbytes = 0;
}
size_t TwoWire::write(uint8_t b)
{
    if (i2c_dev >= 0) {
        if (i2c_nbytes == 0) i2c_reg = b;
        else mock_imu_regs[i2c_dev][(i2c_reg + i2c_nbytes - 1) & 0x7F] = b;
    }
    i2c_nbytes++;
    return 1;
}
uint8_t TwoWire::endTransmission(bool)
{
    return (i2c_dev >= 0 && mock_imu_present[i2c_dev]) ? 0 : 2; /* 2 = NACK on address */
}
uint8_t TwoWire::requestFrom(uint8_t addr, uint8_t n)
{
    int dev = (addr == 0x68 || addr == 0x69) ? addr - 0x68 : -1;
    if (dev < 0 || !mock_imu_present[dev]) {
        i2c_read_left = 0;
        return 0;
    }
    i2c_read_ptr = &mock_imu_regs[dev][i2c_reg];
    i2c_read_left = n;
    return n;
}
int TwoWire::read(void)
{
    if (i2c_read_left <= 0) return -1;
    i2c_read_left--;
    return *i2c_read_ptr++;
}
