/* Host mock of the Arduino Wire (I2C master) API with two fake MPU6050s. */
#ifndef MOCK_WIRE_H
#define MOCK_WIRE_H
#include <stddef.h>
#include <stdint.h>

class TwoWire {
public:
    void begin(void);
    void setClock(uint32_t hz);
    void setWireTimeout(uint32_t timeout_us, bool reset);
    void beginTransmission(uint8_t addr);
    size_t write(uint8_t b);
    uint8_t endTransmission(bool stop = true);
    uint8_t requestFrom(uint8_t addr, uint8_t n);
    int read(void);
};
extern TwoWire Wire;

/* test side: register file (0x00..0x7F) of the IMU at 0x68 + i, and whether it answers */
extern uint8_t mock_imu_regs[2][128];
extern bool mock_imu_present[2];
#endif
