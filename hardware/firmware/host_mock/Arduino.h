/* Host mock of the few Arduino core APIs firmware.cpp uses, for test_firmware_host.cpp.
 * Time, the UART and the pins are plain globals the test drives and inspects. */
#ifndef MOCK_ARDUINO_H
#define MOCK_ARDUINO_H
#include <stddef.h>
#include <stdint.h>

#define HIGH 1
#define LOW 0
#define OUTPUT 1
#define INPUT 0

void pinMode(uint8_t pin, uint8_t mode);
void digitalWrite(uint8_t pin, uint8_t value);
void analogWrite(uint8_t pin, int value);
unsigned long millis(void);
unsigned long micros(void);

class HardwareSerial {
public:
    void begin(unsigned long baud);
    int available(void);
    size_t readBytes(uint8_t *buf, size_t n);
    size_t write(const uint8_t *buf, size_t n);
    int availableForWrite(void);
};
extern HardwareSerial Serial;

/* --- test side ------------------------------------------------------------------------- */
extern unsigned long mock_us;             /* the clock: micros() */
extern int mock_tx_room;                  /* what availableForWrite() returns */
extern uint8_t mock_pin_digital[32];
extern int mock_pin_pwm[32];
extern unsigned long mock_baud;
void mock_rx_push(const uint8_t *data, size_t n);  /* bytes "from the host" */
size_t mock_tx_take(uint8_t *out, size_t cap);     /* bytes "to the host" since the last call */
#endif
