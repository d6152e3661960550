/*
 * test_firmware_host.cpp -- firmware.cpp's logic on the host, against the mocks in host_mock/
 * (clock, UART, pins, two fake MPU6050s).  Checks: BOOT status, 500 Hz SAMPLE frames carrying
 * the IMU registers, ENABLE/COMMAND with saturation to the limit, the 100 ms watchdog, and the
 * IMU fault report, the STATUS(rx-errors) count of bad frames received, per-joint duty caps
 * (DUTY_CAPS) and per-link rate limits (LIMITS).  Prints "N passed, N failed".
 */
#include <math.h>
#include <stdio.h>
#include <string.h>

#include <vector>

#include "Arduino.h"
#include "Wire.h"
#include "avr/eeprom.h"
#include "frame_codec.h"

void setup(void);
void loop(void);

static int passed, failed;
#define CHECK(cond, what)                                                        \
    do {                                                                         \
        if (cond) {                                                              \
            passed++;                                                            \
        } else {                                                                 \
            failed++;                                                            \
            printf("FAIL line %d: %s  [%s]\n", __LINE__, what, #cond);           \
        }                                                                        \
    } while (0)

static std::vector<fc_frame_t> frames;
static fc_decoder_t host_decoder;
static uint8_t host_seq;

static void on_frame(const fc_frame_t *f, void *) { frames.push_back(*f); }

static void run_for(unsigned long us, unsigned long step = 50)
{
    unsigned long end = mock_us + us;
    uint8_t buf[4096];
    while (mock_us < end) {
        loop();
        mock_us += step;
        size_t n = mock_tx_take(buf, sizeof buf);
        fc_decoder_feed(&host_decoder, buf, n, on_frame, NULL);
    }
}

static void host_send(uint8_t type, const uint8_t *payload, uint8_t len)
{
    uint8_t frame[FC_MAX_FRAME];
    size_t n = fc_encode(frame, sizeof frame, type, host_seq++, payload, len);
    mock_rx_push(frame, n);
}

static void send_enable(int enable, uint16_t limit)
{
    uint8_t p[3] = {(uint8_t)enable, 0, 0};
    fc_put_u16(p + 1, limit);
    host_send(FC_TYPE_ENABLE, p, 3);
}

static void send_command(int16_t a, int16_t b)
{
    uint8_t p[5] = {2};
    fc_put_u16(p + 1, (uint16_t)a);
    fc_put_u16(p + 3, (uint16_t)b);
    host_send(FC_TYPE_COMMAND, p, 5);
}

static int count(uint8_t type, int code = -1)
{
    int k = 0;
    for (const fc_frame_t &f : frames)
        if (f.type == type && (code < 0 || f.payload[0] == code)) k++;
    return k;
}

static const fc_frame_t *last(uint8_t type)
{
    for (size_t i = frames.size(); i-- > 0;)
        if (frames[i].type == type) return &frames[i];
    return NULL;
}

static void set_imu(int i, int16_t ax, int16_t ay, int16_t gz)
{
    uint8_t *r = mock_imu_regs[i];
    r[0x3B] = (uint8_t)((uint16_t)ax >> 8);
    r[0x3C] = (uint8_t)ax;
    r[0x3D] = (uint8_t)((uint16_t)ay >> 8);
    r[0x3E] = (uint8_t)ay;
    r[0x47] = (uint8_t)((uint16_t)gz >> 8);
    r[0x48] = (uint8_t)gz;
}

int main(void)
{
    fc_decoder_init(&host_decoder);
    memset(mock_eeprom, 0xFF, sizeof mock_eeprom); /* a new board: EEPROM erased */
    set_imu(0, 4660, -2000, 500);
    set_imu(1, -8192, 7, -32768);
    mock_us = 1000;
    setup();
    run_for(0, 1);
    {
        uint8_t buf[256];
        size_t n = mock_tx_take(buf, sizeof buf);
        fc_decoder_feed(&host_decoder, buf, n, on_frame, NULL);
    }
    CHECK(mock_baud == 250000UL, "serial at 250000 baud");
    CHECK(count(FC_TYPE_STATUS, FC_STATUS_BOOT) == 1, "STATUS(boot) after reset");
    CHECK(mock_imu_regs[0][0x1C] == 0x08 && mock_imu_regs[1][0x1B] == 0x10, "MPU6050 set to +-4 g, +-1000 deg/s");

    /* samples at 500 Hz with the IMU registers */
    frames.clear();
    run_for(100000);
    int samples = count(FC_TYPE_SAMPLE);
    CHECK(samples >= 49 && samples <= 51, "50 samples in 100 ms");
    const fc_frame_t *s = last(FC_TYPE_SAMPLE);
    int32_t f[32];
    int nf = s ? fc_payload_to_fields(s->type, s->payload, s->len, f, 32) : -1;
    CHECK(nf == 9, "sample has 2 links");
    CHECK(nf == 9 && f[3] == 4660 && f[4] == -2000 && f[5] == 500, "link 1 ax, ay, gz");
    CHECK(nf == 9 && f[6] == -8192 && f[7] == 7 && f[8] == -32768, "link 2 ax, ay, gz");
    CHECK(nf == 9 && (f[1] & FC_FLAG_ENABLED) == 0, "not enabled after boot");
    {
        uint32_t t_prev = 0, bad = 0;
        int k = 0;
        for (const fc_frame_t &fr : frames) {
            if (fr.type != FC_TYPE_SAMPLE) continue;
            uint32_t t = fc_get_u32(fr.payload);
            if (k++ && (t - t_prev < 1900 || t - t_prev > 2100)) bad++;
            t_prev = t;
        }
        CHECK(bad == 0, "samples 2 ms apart (device timestamps)");
    }

    set_imu(1, -8192, 7, -300); /* link 2 below the rate limit from here on */
    run_for(5000);

    /* command while disabled: ignored */
    send_command(500, 500);
    run_for(5000);
    CHECK(mock_pin_pwm[9] == 0 && mock_pin_pwm[10] == 0, "no motor output while disabled");

    /* enable with a 500 per mille limit: the limit ramps up over 500 ms, then saturates */
    frames.clear();
    send_enable(1, 500);
    run_for(3000);
    CHECK(count(FC_TYPE_STATUS, FC_STATUS_ENABLED) == 1, "STATUS(enabled)");
    {
        /* command 800 every 5 ms; PWM at 100 ms, 240 ms (first half of the ramp) and after it */
        int pwm_100 = -1, pwm_240 = -1, max_first_half = 0;
        for (int k = 0; k < 120; ++k) {
            send_command(800, -200);
            run_for(5000);
            unsigned long since = (unsigned long)(k + 1) * 5 + 3;
            if (since <= 250 && mock_pin_pwm[9] > max_first_half) max_first_half = mock_pin_pwm[9];
            if (k == 19) pwm_100 = mock_pin_pwm[9];
            if (k == 47) pwm_240 = mock_pin_pwm[9];
        }
        CHECK(pwm_100 > 0 && pwm_100 <= 255 * 500 / 1000 * 110 / 500 + 1, "ramp: at ~100 ms at most ~22 % of the limit");
        CHECK(pwm_240 > pwm_100, "ramp rises");
        CHECK(max_first_half <= 255 * 250 / 1000 + 1, "first half of the ramp: at most half the limit (PWM 63)");
    }
    CHECK(mock_pin_pwm[9] == 500 * 255 / 1000, "motor 1 saturated to the limit (PWM 127) after the ramp");
    CHECK(mock_pin_digital[7] == HIGH && mock_pin_digital[8] == LOW, "motor 1 forward");
    CHECK(mock_pin_pwm[10] == 200 * 255 / 1000, "motor 2 duty 200 (PWM 51)");
    CHECK(mock_pin_digital[11] == LOW && mock_pin_digital[12] == HIGH, "motor 2 reverse");
    s = last(FC_TYPE_SAMPLE);
    CHECK(s && (s->payload[4] & FC_FLAG_ENABLED) && (s->payload[4] & FC_FLAG_SATURATED), "flags enabled+saturated");

    /* commands every 5 ms keep it alive for 300 ms */
    for (int k = 0; k < 60; ++k) {
        send_command(100, 100);
        run_for(5000);
    }
    CHECK(count(FC_TYPE_STATUS, FC_STATUS_WATCHDOG) == 0, "no watchdog trip with commands at 200 Hz");
    CHECK(mock_pin_pwm[9] == 25, "motor 1 follows the commands");

    /* silence: after 100 ms the watchdog turns the motors off */
    run_for(90000);
    CHECK(mock_pin_pwm[9] == 25, "still on after 90 ms");
    run_for(20000);
    CHECK(count(FC_TYPE_STATUS, FC_STATUS_WATCHDOG) == 1, "STATUS(watchdog) after 100 ms without a command");
    CHECK(mock_pin_pwm[9] == 0 && mock_pin_pwm[10] == 0, "motors off after the watchdog");
    CHECK(mock_pin_digital[7] == LOW && mock_pin_digital[8] == LOW, "bridge coasting");
    s = last(FC_TYPE_SAMPLE);
    CHECK(s && !(s->payload[4] & FC_FLAG_ENABLED) && (s->payload[4] & FC_FLAG_WATCHDOG), "flags watchdog, disabled");
    send_command(300, 300);
    run_for(5000);
    CHECK(mock_pin_pwm[9] == 0, "commands after a trip need a new ENABLE");

    /* a limit of 1000 is capped at DUTY_LIMIT_MAX (800); ENABLE(0) reports the largest duty applied */
    frames.clear();
    send_enable(1, 1000);
    run_for(3000);
    {
        const fc_frame_t *st = last(FC_TYPE_STATUS);
        CHECK(st && st->payload[0] == FC_STATUS_ENABLED && fc_get_u16(st->payload + 2) == 800,
              "STATUS(enabled) reports the capped limit 800");
    }
    for (int k = 0; k < 120; ++k) {
        send_command(1000, -1000);
        run_for(5000);
    }
    CHECK(mock_pin_pwm[9] == 800 * 255 / 1000, "full command gives 80 % (PWM 204), never 100 %");
    frames.clear();
    send_enable(0, 0);
    run_for(3000);
    CHECK(mock_pin_pwm[9] == 0 && count(FC_TYPE_STATUS, FC_STATUS_DISABLED) == 1, "ENABLE(0) stops the motors");
    {
        const fc_frame_t *st = last(FC_TYPE_STATUS);
        CHECK(st && fc_get_u16(st->payload + 2) == 800, "STATUS(disabled) detail = max duty applied (800)");
    }

    /* e-stop: motors off at once, ENABLE(1) refused until ENABLE(0) */
    send_enable(1, 800);
    for (int k = 0; k < 120; ++k) {
        send_command(600, 600);
        run_for(5000);
    }
    CHECK(mock_pin_pwm[9] == 600 * 255 / 1000, "driving before the e-stop");
    frames.clear();
    host_send(FC_TYPE_ESTOP, NULL, 0);
    run_for(1000);
    CHECK(mock_pin_pwm[9] == 0 && mock_pin_pwm[10] == 0, "ESTOP: motors off");
    CHECK(count(FC_TYPE_STATUS, FC_STATUS_ESTOP) == 1, "STATUS(estop)");
    send_enable(1, 800);
    send_command(600, 600);
    run_for(3000);
    CHECK(mock_pin_pwm[9] == 0 && count(FC_TYPE_STATUS, FC_STATUS_ENABLED) == 0, "ENABLE(1) refused while e-stopped");
    CHECK(count(FC_TYPE_STATUS, FC_STATUS_ESTOP) == 2, "the refusal is reported");
    s = last(FC_TYPE_SAMPLE);
    CHECK(s && (s->payload[4] & FC_FLAG_ESTOP) && !(s->payload[4] & FC_FLAG_ENABLED), "flags e-stop, disabled");
    send_enable(0, 0);
    run_for(3000);
    send_enable(1, 800);
    run_for(3000);
    CHECK(count(FC_TYPE_STATUS, FC_STATUS_ENABLED) == 1, "ENABLE(0) then ENABLE(1) re-arms");

    /* soft limits: link 2 faster than the firmware's 15 rad/s (28185 counts) */
    for (int k = 0; k < 120; ++k) {
        send_command(600, 600);
        run_for(5000);
    }
    CHECK(mock_pin_pwm[9] == 153, "driving at 60 % inside the limits");
    frames.clear();
    set_imu(1, -8192, 7, -30000);
    send_command(600, 600);
    run_for(5000);
    CHECK(mock_pin_pwm[9] == 0 && mock_pin_pwm[10] == 0, "rate limit: motors off");
    {
        const fc_frame_t *st = last(FC_TYPE_STATUS);
        CHECK(st && st->payload[0] == FC_STATUS_LIMIT && fc_get_u16(st->payload + 2) == 0x20,
              "STATUS(limit) names link 2's rate (bit 5)");
    }
    send_command(600, 600);
    run_for(5000);
    CHECK(mock_pin_pwm[9] == 0, "commands stay cut while outside the limit");
    set_imu(1, -8192, 7, -300);
    run_for(3000);
    send_command(600, 600);
    run_for(5000);
    CHECK(mock_pin_pwm[9] > 0 && mock_pin_pwm[9] < 153 * 30 / 500 + 2, "back inside: the ramp starts again");
    CHECK(count(FC_TYPE_STATUS, FC_STATUS_WATCHDOG) == 0 && count(FC_TYPE_STATUS, FC_STATUS_LIMIT) == 1,
          "one limit report, no watchdog");
    /* the host's cone for link 1 around its reading (7530, -3232) = 1 g, half-width 10 deg */
    set_imu(0, 7530, -3232, 500);
    {
        uint8_t p[17] = {2};
        double n = sqrt(7530.0 * 7530.0 + 3232.0 * 3232.0);
        int16_t cx = (int16_t)lrint(16384 * 7530.0 / n), cy = (int16_t)lrint(-16384 * 3232.0 / n);
        int16_t c = (int16_t)lrint(16384 * cos(10 * M_PI / 180));
        fc_put_u16(p + 1, (uint16_t)cx);
        fc_put_u16(p + 3, (uint16_t)cy);
        fc_put_u16(p + 5, (uint16_t)c);
        fc_put_u16(p + 7, 0);
        fc_put_u16(p + 9, 0);
        fc_put_u16(p + 11, 0);
        fc_put_u16(p + 13, (uint16_t)(int16_t)-16384); /* no cone on link 2 */
        fc_put_u16(p + 15, 0);
        host_send(FC_TYPE_LIMITS, p, 17);
    }
    for (int k = 0; k < 120; ++k) {
        send_command(600, 600);
        run_for(5000);
    }
    CHECK(mock_pin_pwm[9] == 153, "inside the cone: driving");
    frames.clear();
    set_imu(0, 5000, 0, 500); /* 23 deg away from the axis, but 0.61 g: accelerating, no verdict */
    send_command(600, 600);
    run_for(5000);
    CHECK(mock_pin_pwm[9] == 153, "a reading far from 1 g is not judged");
    set_imu(0, 8192, 0, 500); /* 1 g, 23 deg away from the cone's axis */
    send_command(600, 600);
    run_for(16000);
    CHECK(mock_pin_pwm[9] == 153, "outside for 8 samples: not yet (a jerk is not a pose)");
    send_command(600, 600);
    run_for(6000);
    {
        const fc_frame_t *st = last(FC_TYPE_STATUS);
        CHECK(mock_pin_pwm[9] == 0, "outside the cone: motors off");
        CHECK(st && st->payload[0] == FC_STATUS_LIMIT && fc_get_u16(st->payload + 2) == 0x01,
              "STATUS(limit) names link 1's position (bit 0)");
    }
    set_imu(0, 5000, 0, 500);
    send_command(600, 600);
    run_for(5000);
    CHECK(mock_pin_pwm[9] == 0, "no verdict while accelerating: the limit holds");
    set_imu(0, 4660, -2000, 500);
    send_enable(0, 0);
    run_for(3000);

    /* a corrupted command is skipped */
    send_enable(1, 1000);
    run_for(2000);
    {
        uint8_t p[5] = {2, 0xE8, 0x03, 0xE8, 0x03};
        uint8_t frame[FC_MAX_FRAME];
        size_t n = fc_encode(frame, sizeof frame, FC_TYPE_COMMAND, 9, p, 5);
        frame[6] ^= 0x10;
        mock_rx_push(frame, n);
    }
    frames.clear();
    run_for(3000);
    CHECK(mock_pin_pwm[9] == 0, "a CRC-failing command is not applied");
    CHECK(count(FC_TYPE_STATUS, FC_STATUS_RX_ERRORS) == 1, "the bad frame is reported in STATUS(rx-errors)");
    {
        const fc_frame_t *st = last(FC_TYPE_STATUS);
        CHECK(st && st->payload[0] == FC_STATUS_RX_ERRORS && fc_get_u16(st->payload + 2) == 1, "rx-errors count 1");
    }

    /* IMU 2 stops answering */
    frames.clear();
    mock_imu_present[1] = false;
    run_for(10000);
    CHECK(count(FC_TYPE_STATUS, FC_STATUS_IMU_FAULT) == 1, "one STATUS(imu fault)");
    {
        const fc_frame_t *st = last(FC_TYPE_STATUS);
        CHECK(st && st->payload[0] == FC_STATUS_IMU_FAULT && fc_get_u16(st->payload + 2) == 2, "fault mask = link 2");
    }
    s = last(FC_TYPE_SAMPLE);
    CHECK(s && (s->payload[4] & FC_FLAG_IMU_FAULT), "samples flag the IMU fault");

    /* a full TX buffer drops samples instead of blocking */
    frames.clear();
    mock_tx_room = 10;
    run_for(20000);
    CHECK(count(FC_TYPE_SAMPLE) == 0, "no samples while the UART buffer is full");
    mock_tx_room = 63;
    run_for(10000);
    CHECK(count(FC_TYPE_SAMPLE) >= 4, "samples resume");
    CHECK(host_decoder.crc_errors == 0 && host_decoder.length_errors == 0, "clean frames from the firmware");

    /* identity: IDENTIFY on a new board, NAME stored in EEPROM (not while enabled) */
    mock_imu_present[1] = true;
    set_imu(0, 7530, -3232, 500); /* back inside link 1's cone */
    send_enable(0, 0);
    run_for(30000);
    frames.clear();
    host_send(FC_TYPE_IDENTIFY, NULL, 0);
    run_for(3000);
    {
        const fc_frame_t *id = last(FC_TYPE_IDENTITY);
        CHECK(id && id->len == 2 && id->payload[0] == 2 && id->payload[1] == 0, "IDENTITY of an unnamed board");
    }
    {
        uint8_t p[1 + 8] = {8, 'l', 'e', 'f', 't', '-', 'a', 'r', 'm'};
        host_send(FC_TYPE_NAME, p, sizeof p);
        run_for(3000);
        const fc_frame_t *id = last(FC_TYPE_IDENTITY);
        CHECK(id && id->len == 10 && memcmp(id->payload + 2, "left-arm", 8) == 0, "NAME answered with the new IDENTITY");
        CHECK(mock_eeprom[1] == 8 && memcmp(mock_eeprom + 2, "left-arm", 8) == 0, "the name is in EEPROM");
        send_enable(1, 800);
        run_for(2000);
        uint8_t q[1 + 5] = {5, 'o', 't', 'h', 'e', 'r'};
        host_send(FC_TYPE_NAME, q, sizeof q);
        run_for(2000);
        id = last(FC_TYPE_IDENTITY);
        CHECK(id && id->len == 10 && memcmp(mock_eeprom + 2, "left-arm", 8) == 0, "no EEPROM write while enabled");
        send_enable(0, 0);
        run_for(3000);
    }

    /* per-joint duty caps (DUTY_CAPS): joint 2 capped at 391 per mille, joint 1 keeps the ENABLE limit */
    {
        uint8_t p[5] = {2};
        fc_put_u16(p + 1, 900); /* above DUTY_LIMIT_MAX: taken as 800 */
        fc_put_u16(p + 3, 391);
        host_send(FC_TYPE_DUTY_CAPS, p, 5);
        frames.clear();
        send_enable(1, 800);
        for (int k = 0; k < 120; ++k) { /* 600 ms: past the ramp */
            send_command(700, -700);
            run_for(5000);
        }
        CHECK(mock_pin_pwm[9] == 700 * 255 / 1000, "joint 1 below its cap: applied as commanded (PWM 178)");
        CHECK(mock_pin_pwm[10] == 391 * 255 / 1000 && mock_pin_digital[12] && !mock_pin_digital[11],
              "joint 2 clipped to its own cap, direction kept (PWM 99)");
        const fc_frame_t *sm = last(FC_TYPE_SAMPLE);
        CHECK(sm && (sm->payload[4] & FC_FLAG_SATURATED), "the clip is flagged SATURATED");
        CHECK(count(FC_TYPE_STATUS, FC_STATUS_RX_ERRORS) == 0, "DUTY_CAPS is a valid frame, not an rx error");
        send_command(-900, 300);
        run_for(5000);
        CHECK(mock_pin_pwm[9] == 800 * 255 / 1000 && mock_pin_pwm[10] == 300 * 255 / 1000,
              "joint 1 at the ENABLE limit (800), joint 2 under its cap untouched");
        /* while the ramp is below a cap, the ramp limits: 100 ms after a re-enable it is ~160 */
        send_enable(0, 0);
        run_for(3000);
        const fc_frame_t *st = last(FC_TYPE_STATUS);
        CHECK(st && st->payload[0] == FC_STATUS_DISABLED && fc_get_u16(st->payload + 2) == 800,
              "STATUS(disabled): the largest duty applied");
        send_enable(1, 800);
        for (int k = 0; k < 20; ++k) {
            send_command(700, 700);
            run_for(5000);
        }
        CHECK(mock_pin_pwm[10] > 0 && mock_pin_pwm[10] == mock_pin_pwm[9], "during the ramp both joints get the ramped limit");
        fc_put_u16(p + 3, 20);
        host_send(FC_TYPE_DUTY_CAPS, p, 5);
        run_for(1000);
        CHECK(mock_pin_pwm[10] == 20 * 255 / 1000 && mock_pin_pwm[9] > 20 * 255 / 1000, "a tighter cap acts at once");
        fc_put_u16(p + 1, 800);
        fc_put_u16(p + 3, 800);
        host_send(FC_TYPE_DUTY_CAPS, p, 5); /* the caps back at DUTY_LIMIT_MAX */
        send_enable(0, 0);
        run_for(3000);
    }
    /* per-link rate limits from LIMITS: link 1 may turn at 5000 counts, link 2 at 20000 */
    {
        uint8_t p[17] = {2};
        fc_put_u16(p + 5, (uint16_t)(int16_t)-16384); /* no cones */
        fc_put_u16(p + 7, 5000);
        fc_put_u16(p + 13, (uint16_t)(int16_t)-16384);
        fc_put_u16(p + 15, 20000);
        host_send(FC_TYPE_LIMITS, p, 17);
        set_imu(0, 7530, -3232, 4000);
        set_imu(1, -8192, 7, -15000); /* above link 1's limit, below its own */
        send_enable(1, 800);
        frames.clear();
        for (int k = 0; k < 120; ++k) {
            send_command(600, 600);
            run_for(5000);
        }
        CHECK(mock_pin_pwm[9] == 153 && mock_pin_pwm[10] == 153 && count(FC_TYPE_STATUS, FC_STATUS_LIMIT) == 0,
              "link 2 at 15000 counts is inside its own 20000: driving");
        set_imu(0, 7530, -3232, -6000); /* link 1 above its own 5000 */
        send_command(600, 600);
        run_for(5000);
        const fc_frame_t *st = last(FC_TYPE_STATUS);
        CHECK(mock_pin_pwm[9] == 0 && mock_pin_pwm[10] == 0 && st && st->payload[0] == FC_STATUS_LIMIT &&
                  fc_get_u16(st->payload + 2) == 0x10,
              "link 1 above its own rate limit: motors off, STATUS(limit) bit 4 alone");
        set_imu(0, 7530, -3232, 500);
        set_imu(1, -8192, 7, -300);
        fc_put_u16(p + 7, 0); /* back to the firmware's own limit */
        fc_put_u16(p + 15, 0);
        host_send(FC_TYPE_LIMITS, p, 17);
        send_enable(0, 0);
        run_for(3000);
    }

    /* thermal limit: full duty on joint 1 heats its winding model; the mean square duty reaches
       DUTY_RMS_MAX^2 = 720^2 at t = -tau ln(1 - (720/800)^2) = 54.5 s (tau = 2^14 samples of 2 ms) */
    {
        const double tau = 16384 * 0.002, t_trip = -tau * log(1.0 - 0.81);
        run_for(200000000UL, 1000); /* 200 s = 6 tau with the motors off: the earlier tests' heat gone */
        unsigned long start = mock_us;
        double tripped_at = -1;
        int pwm_after = -1;
        frames.clear();
        send_enable(1, 800);
        for (int k = 0; k < 12000; ++k) { /* 60 s of commands every 5 ms */
            send_command(800, 0);
            run_for(5000, 250);
            if (tripped_at < 0 && count(FC_TYPE_STATUS, FC_STATUS_THERMAL) > 0) {
                tripped_at = (mock_us - start) * 1e-6;
                pwm_after = -1;
            }
            if (tripped_at > 0 && (mock_us - start) * 1e-6 > tripped_at + 0.1) pwm_after = mock_pin_pwm[9];
        }
        CHECK(tripped_at > t_trip - 0.1 && tripped_at < t_trip + 0.6, "STATUS(thermal) at the model's 54.5 s (+0.5 s ramp)");
        CHECK(pwm_after == 720 * 255 / 1000, "a hot joint's duty is capped at DUTY_RMS_MAX");
        const fc_frame_t *st = last(FC_TYPE_SAMPLE);
        CHECK(st && (st->payload[4] & FC_FLAG_THERMAL), "samples flag THERMAL");
        for (int k = 0; k < 4000; ++k) { /* 20 s at zero duty: it cools below 0.9 x 720 rms */
            send_command(0, 0);
            run_for(5000, 250);
        }
        send_command(800, 0);
        run_for(5000, 250);
        CHECK(mock_pin_pwm[9] == 800 * 255 / 1000, "cooled: full duty again");
        send_enable(0, 0);
        run_for(3000);
    }

    printf("%d passed, %d failed\n", passed, failed);
    return failed ? 1 : 0;
}
