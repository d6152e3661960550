/*
 * harness.c -- firmware in the loop: the compiled firmware.elf on simavr as an ATmega328P at
 * 16 MHz, with the arm's peripherals around it (paper Section 4.2, hardware/README.md):
 *
 *  - two MPU6050 on the TWI bus (7-bit addresses 0x68 and 0x69): the registers the firmware
 *    writes (PWR_MGMT_1, SMPLRT_DIV, CONFIG, GYRO_CONFIG, ACCEL_CONFIG) and reads (ACCEL_XOUT_H ..
 *    GYRO_ZOUT_L, burst, auto-increment, latched at the start of a read like the chip's shadow
 *    registers), WHO_AM_I; data scaled by the programmed full-scale ranges;
 *  - the two H-bridges: PWM duty of D9 / D10 (Timer1 compare registers while the compare output
 *    drives the pin, else the pin's level) and the direction pins D7/D8, D11/D12;
 *  - the UART bridged byte for byte to a pseudo-terminal (the port the host opens), with the
 *    UART's receive flow control; bytes the host does not read in time are dropped (like a full
 *    USB CDC buffer).
 *
 * AVR time is paced to the wall clock (--speed 1, default; 0 = as fast as possible).  The physics
 * lives on the Python side (teleop_drake/hardware/firmware_device.py): every --tick-us of AVR time
 * (default 1000 us, the MPU6050's 1 kHz output rate) the harness writes a TICK record on stdout
 * and reads stdin (without blocking, every --io-us of AVR time, default 250) for the new IMU
 * readings (the pty is served at the same period, the AVR paced to the wall clock); it
 * blocks when the physics is more than --max-lag ticks (default 4) behind, so the MPU6050
 * registers are never older than that; --lockstep (= --max-lag 0) waits after every tick
 * (deterministic; each tick then costs a round trip).  Records, all little-endian:
 *
 *   harness -> host:  'H' hello: u24 version, char pty[64]                                (68 bytes)
 *                     'T' tick:  struct tick_msg below                                     (64 bytes)
 *                     'p' peek answer: u16 len, then len bytes of data space
 *                     's' stats: struct stats_msg below
 *   host -> harness:  'I' + 12 float32: per IMU ax, ay, az (g), gx, gy, gz (rad/s)
 *                     'P' + u16 addr + u16 len: peek AVR data space (SRAM/IO)
 *                     'W' + u16 addr + u16 len + bytes: poke
 *                     'R': reset the AVR (power-on reset; the MPU6050s keep their registers)
 *                     'S': loop-timing statistics
 *                     'Q': quit
 *
 * --watch ADDR (up to 4 times) copies that data-space byte into every tick (the Python side
 * watches the firmware's `enabled` flag to model the operator letting go of the arm).
 * --host-gate-us G (tests, with the host paced on the device clock): while the first watched
 * byte (the firmware's `enabled`) is set, the AVR does not run more than G us of its time past
 * the last byte from the host; it waits for the host instead, so a host descheduled by a loaded
 * machine stalls the device clock with it rather than tripping the 100 ms watchdog.  A host
 * that never sends again leaves the AVR waiting (it stands for a device whose clock is the host's).
 * --tcp: the UART on a TCP socket on 127.0.0.1 instead of a pty (the hello then names
 * "socket://127.0.0.1:PORT"); one host at a time, the next one after it disconnects.  Bytes on a
 * pty pass through the kernel's tty worker, which a loaded machine can starve; loopback TCP does not.
 * --loop ADDR (byte address of the firmware's loop(), from avr-nm) makes the harness count the
 * cycles of every loop() iteration; iterations that used the TWI bus are the sample iterations.
 */
#define _DEFAULT_SOURCE
#include <errno.h>
#include <fcntl.h>
#include <math.h>
#include <pty.h>
#include <signal.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <arpa/inet.h>
#include <netinet/in.h>
#include <netinet/tcp.h>
#include <sys/ioctl.h>
#include <sys/socket.h>
#include <termios.h>
#include <time.h>
#include <unistd.h>

#include "avr_twi.h"
#include "avr_uart.h"
#include "sim_avr.h"
#include "sim_elf.h"
#include "sim_irq.h"

#define HARNESS_VERSION 2u
#define N_IMU 2
#define F_CPU 16000000UL

/* ATmega328P data-space addresses */
#define R_DDRB 0x24
#define R_PORTB 0x25
#define R_DDRD 0x2A
#define R_PORTD 0x2B
#define R_TCCR1A 0x80
#define R_OCR1AL 0x88
#define R_OCR1AH 0x89
#define R_OCR1BL 0x8A
#define R_OCR1BH 0x8B

/* ---------------------------------------------------------------- MPU6050 on the TWI bus */
typedef struct {
    avr_irq_t *irq;
    uint8_t addr7;
    uint8_t regs[128];
    uint8_t shadow[128];
    uint8_t reg;       /* register pointer */
    int selected;      /* 0, or the SLA byte that addressed us */
    int index;         /* bytes written in this transaction */
    uint32_t reads, writes;
} mpu6050_t;

static void mpu_reset_regs(mpu6050_t *m)
{
    memset(m->regs, 0, sizeof m->regs);
    m->regs[0x6B] = 0x40; /* PWR_MGMT_1: SLEEP after power-up */
    m->regs[0x75] = 0x68; /* WHO_AM_I */
}

static void mpu_twi_hook(struct avr_irq_t *irq, uint32_t value, void *param)
{
    mpu6050_t *m = (mpu6050_t *)param;
    avr_twi_msg_irq_t v;
    (void)irq;
    v.u.v = value;
    if (v.u.twi.msg & TWI_COND_STOP) {
        m->selected = 0;
        m->index = 0;
    }
    if (v.u.twi.msg & TWI_COND_START) {
        m->selected = 0;
        m->index = 0;
        if ((v.u.twi.addr >> 1) == m->addr7) {
            m->selected = v.u.twi.addr;
            if (v.u.twi.addr & 1) memcpy(m->shadow, m->regs, sizeof m->regs); /* burst reads are coherent */
            avr_raise_irq(m->irq + TWI_IRQ_INPUT, avr_twi_irq_msg(TWI_COND_ACK, m->selected, 1));
        }
    }
    if (!m->selected) return;
    if (v.u.twi.msg & TWI_COND_WRITE) {
        avr_raise_irq(m->irq + TWI_IRQ_INPUT, avr_twi_irq_msg(TWI_COND_ACK, m->selected, 1));
        if (m->index == 0) {
            m->reg = v.u.twi.data & 0x7F;
        } else {
            m->regs[m->reg] = v.u.twi.data;
            m->reg = (m->reg + 1) & 0x7F;
            m->writes++;
        }
        m->index++;
    }
    if (v.u.twi.msg & TWI_COND_READ) {
        uint8_t data = m->shadow[m->reg];
        m->reg = (m->reg + 1) & 0x7F;
        m->reads++;
        avr_raise_irq(m->irq + TWI_IRQ_INPUT, avr_twi_irq_msg(TWI_COND_READ, m->selected, data));
    }
}

static const char *mpu_irq_names[2] = {"8>mpu6050.out", "32<mpu6050.in"};

static void mpu_attach(avr_t *avr, mpu6050_t *m, uint8_t addr7)
{
    memset(m, 0, sizeof *m);
    m->addr7 = addr7;
    mpu_reset_regs(m);
    m->irq = avr_alloc_irq(&avr->irq_pool, 0, 2, mpu_irq_names);
    avr_irq_register_notify(m->irq + TWI_IRQ_OUTPUT, mpu_twi_hook, m);
    avr_connect_irq(m->irq + TWI_IRQ_INPUT, avr_io_getirq(avr, AVR_IOCTL_TWI_GETIRQ(0), TWI_IRQ_INPUT));
    avr_connect_irq(avr_io_getirq(avr, AVR_IOCTL_TWI_GETIRQ(0), TWI_IRQ_OUTPUT), m->irq + TWI_IRQ_OUTPUT);
}

static int16_t sat16(double x)
{
    if (!(x == x)) return 0;
    if (x > 32767.0) return 32767;
    if (x < -32768.0) return -32768;
    return (int16_t)lrint(x);
}

static void put_be16(uint8_t *p, int16_t v)
{
    p[0] = (uint8_t)((uint16_t)v >> 8);
    p[1] = (uint8_t)((uint16_t)v & 0xFF);
}

/* New physical readings: accel in g, gyro in rad/s, scaled by the programmed full-scale ranges. */
static void mpu_set(mpu6050_t *m, const float *phys)
{
    static const double gyro_lsb[4] = {131.0, 65.5, 32.8, 16.4}; /* LSB per deg/s */
    double accel_lsb = 16384.0 / (double)(1 << ((m->regs[0x1C] >> 3) & 3));
    double g_lsb = gyro_lsb[(m->regs[0x1B] >> 3) & 3] * 180.0 / M_PI;
    int i;
    if (m->regs[0x6B] & 0x40) return; /* asleep: the data registers do not update */
    for (i = 0; i < 3; ++i) put_be16(m->regs + 0x3B + 2 * i, sat16(phys[i] * accel_lsb));
    put_be16(m->regs + 0x41, sat16((25.0 - 36.53) * 340.0)); /* 25 degC */
    for (i = 0; i < 3; ++i) put_be16(m->regs + 0x43 + 2 * i, sat16(phys[3 + i] * g_lsb));
}

/* ---------------------------------------------------------------- UART <-> pty (or TCP) */
static int pty_master = -1, pty_slave = -1;
static int tcp_listen = -1; /* --tcp: the UART on a TCP socket on 127.0.0.1; pty_master is the host's connection */
static char pty_name[64];
#define TX_KEEP 256
static uint8_t tx_buf[8192];
static size_t tx_len;
static uint8_t rx_buf[4096];
static size_t rx_len, rx_done;
static int uart_xon;
static uint32_t tx_bytes, tx_dropped, rx_bytes;
static avr_cycle_count_t last_rx_cycle;
static avr_irq_t *uart_in_irq;

static void uart_out_hook(struct avr_irq_t *irq, uint32_t value, void *param)
{
    (void)irq;
    (void)param;
    tx_bytes++;
    if (tx_len < sizeof tx_buf)
        tx_buf[tx_len++] = (uint8_t)value;
    else
        tx_dropped++;
}

/* the UART raises XON(1) when its receive FIFO has room again, XOFF(1) when it is full */
static void uart_xon_hook(struct avr_irq_t *irq, uint32_t value, void *param)
{
    (void)irq;
    (void)param;
    if (value) uart_xon = 1;
}

static void uart_xoff_hook(struct avr_irq_t *irq, uint32_t value, void *param)
{
    (void)irq;
    (void)param;
    if (value) uart_xon = 0;
}

static void tcp_accept(void)
{
    int fd;
    while ((fd = accept(tcp_listen, NULL, NULL)) >= 0) {
        int one = 1;
        if (pty_master >= 0) { /* one host at a time: a second connection is closed at once */
            close(fd);
            continue;
        }
        fcntl(fd, F_SETFL, fcntl(fd, F_GETFL) | O_NONBLOCK);
        setsockopt(fd, IPPROTO_TCP, TCP_NODELAY, &one, sizeof one);
        pty_master = fd;
        tx_len = 0; /* a new host gets fresh samples */
    }
}

static void pty_pump(avr_t *avr)
{
    if (tcp_listen >= 0) {
        tcp_accept();
        if (pty_master < 0) { /* no host: keep only the newest bytes, as with nobody reading a pty */
            if (tx_len > TX_KEEP) {
                tx_dropped += (uint32_t)(tx_len - TX_KEEP);
                memmove(tx_buf, tx_buf + (tx_len - TX_KEEP), TX_KEEP);
                tx_len = TX_KEEP;
            }
            return;
        }
    }
    if (tx_len) {
        ssize_t w = tcp_listen >= 0 ? send(pty_master, tx_buf, tx_len, MSG_NOSIGNAL) : write(pty_master, tx_buf, tx_len);
        if (w > 0) {
            memmove(tx_buf, tx_buf + w, tx_len - (size_t)w);
            tx_len -= (size_t)w;
        } else if (w < 0 && (errno == EAGAIN || errno == EWOULDBLOCK)) {
            /* nobody reading: keep only the newest TX_KEEP bytes, like the Uno's small USB-serial
               buffer, so a host that opens the port later does not get seconds-old samples */
            if (tx_len > TX_KEEP) {
                tx_dropped += (uint32_t)(tx_len - TX_KEEP);
                memmove(tx_buf, tx_buf + (tx_len - TX_KEEP), TX_KEEP);
                tx_len = TX_KEEP;
            }
        }
    }
    if (rx_done == rx_len) {
        /* read only what FIONREAD reports: a read() of an empty tty waits for the kernel's tty input
           worker (n_tty_read -> tty_buffer_flush_work), which a loaded machine can starve */
        int waiting = 0;
        ssize_t r = 0;
        if (tcp_listen >= 0) {
            r = recv(pty_master, rx_buf, sizeof rx_buf, MSG_DONTWAIT);
            if (r == 0 || (r < 0 && errno != EAGAIN && errno != EWOULDBLOCK && errno != EINTR)) {
                close(pty_master); /* the host disconnected: wait for the next one */
                pty_master = -1;
                r = 0;
            }
        } else if (ioctl(pty_master, FIONREAD, &waiting) == 0 && waiting > 0) {
            r = read(pty_master, rx_buf, sizeof rx_buf);
        }
        rx_done = 0;
        rx_len = r > 0 ? (size_t)r : 0;
    }
    while (uart_xon && rx_done < rx_len) {
        avr_raise_irq(uart_in_irq, rx_buf[rx_done++]);
        rx_bytes++;
        last_rx_cycle = avr->cycle;
    }
}

static void tcp_attach(void)
{
    struct sockaddr_in addr;
    socklen_t len = sizeof addr;
    int one = 1;
    tcp_listen = socket(AF_INET, SOCK_STREAM, 0);
    memset(&addr, 0, sizeof addr);
    addr.sin_family = AF_INET;
    addr.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    addr.sin_port = 0;
    setsockopt(tcp_listen, SOL_SOCKET, SO_REUSEADDR, &one, sizeof one);
    if (tcp_listen < 0 || bind(tcp_listen, (struct sockaddr *)&addr, sizeof addr) < 0 || listen(tcp_listen, 2) < 0 ||
        getsockname(tcp_listen, (struct sockaddr *)&addr, &len) < 0) {
        fprintf(stderr, "harness: cannot listen on 127.0.0.1: %s\n", strerror(errno));
        exit(2);
    }
    fcntl(tcp_listen, F_SETFL, fcntl(tcp_listen, F_GETFL) | O_NONBLOCK);
    snprintf(pty_name, sizeof pty_name, "socket://127.0.0.1:%u", (unsigned)ntohs(addr.sin_port));
}

static void uart_attach(avr_t *avr, int tcp)
{
    uint32_t flags = 0;
    struct termios tio;
    avr_ioctl(avr, AVR_IOCTL_UART_GET_FLAGS('0'), &flags);
    flags &= ~AVR_UART_FLAG_STDIO;
    avr_ioctl(avr, AVR_IOCTL_UART_SET_FLAGS('0'), &flags);
    avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUTPUT), uart_out_hook, NULL);
    avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUT_XON), uart_xon_hook, NULL);
    avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUT_XOFF), uart_xoff_hook, NULL);
    uart_in_irq = avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_INPUT);
    if (tcp) {
        tcp_attach();
        return;
    }
    if (openpty(&pty_master, &pty_slave, pty_name, NULL, NULL) < 0) {
        fprintf(stderr, "harness: cannot create a pty: %s\n", strerror(errno));
        exit(2);
    }
    tcgetattr(pty_slave, &tio);
    cfmakeraw(&tio);
    tcsetattr(pty_slave, TCSANOW, &tio);
    tcgetattr(pty_master, &tio);
    cfmakeraw(&tio);
    tcsetattr(pty_master, TCSANOW, &tio);
    fcntl(pty_master, F_SETFL, fcntl(pty_master, F_GETFL) | O_NONBLOCK);
    /* pty_slave stays open here, so the master never sees a hang-up between host sessions */
}

/* ---------------------------------------------------------------- motors */
typedef struct {
    float duty[N_IMU]; /* signed fraction of full PWM (+ = IN_A high, IN_B low) */
    uint8_t mode[N_IMU]; /* 0 coast (both inputs low), 1 forward, 2 reverse, 3 brake (both high) */
} motors_t;

static int pin(avr_t *avr, int port_reg, int ddr_reg, int bit)
{
    return (avr->data[ddr_reg] >> bit & 1) && (avr->data[port_reg] >> bit & 1);
}

static void read_motors(avr_t *avr, motors_t *out)
{
    const uint8_t tccr1a = avr->data[R_TCCR1A];
    double pwm[N_IMU];
    int in_a[N_IMU], in_b[N_IMU], i;
    /* D9 = PB1 = OC1A (COM1A1 = bit 7), D10 = PB2 = OC1B (COM1B1 = bit 5); 8-bit phase correct */
    pwm[0] = (tccr1a & 0x80) ? (avr->data[R_OCR1AL] | avr->data[R_OCR1AH] << 8) / 255.0 : pin(avr, R_PORTB, R_DDRB, 1);
    pwm[1] = (tccr1a & 0x20) ? (avr->data[R_OCR1BL] | avr->data[R_OCR1BH] << 8) / 255.0 : pin(avr, R_PORTB, R_DDRB, 2);
    in_a[0] = pin(avr, R_PORTD, R_DDRD, 7); /* D7 */
    in_b[0] = pin(avr, R_PORTB, R_DDRB, 0); /* D8 */
    in_a[1] = pin(avr, R_PORTB, R_DDRB, 3); /* D11 */
    in_b[1] = pin(avr, R_PORTB, R_DDRB, 4); /* D12 */
    for (i = 0; i < N_IMU; ++i) {
        if (pwm[i] > 1.0) pwm[i] = 1.0;
        out->mode[i] = (uint8_t)(in_a[i] && in_b[i] ? 3 : in_a[i] ? 1 : in_b[i] ? 2 : 0);
        out->duty[i] = (float)(out->mode[i] == 1 ? pwm[i] : out->mode[i] == 2 ? -pwm[i] : 0.0);
    }
}

/* ---------------------------------------------------------------- control channel */
#pragma pack(push, 1)
struct tick_msg {
    char tag;               /* 'T' */
    uint8_t mode[N_IMU];    /* bridge modes */
    uint8_t state;          /* simavr cpu state */
    uint32_t seq;
    uint64_t cycle;         /* AVR cycles since power-on (16 MHz) */
    float duty[N_IMU];
    uint64_t last_rx_cycle; /* cycle at which the last host byte entered the UART */
    uint32_t rx_bytes, tx_bytes, tx_dropped;
    uint32_t resets;
    uint32_t mpu_reads[N_IMU];
    uint8_t watch[4];       /* the data-space bytes named by --watch (e.g. the firmware's `enabled`) */
    uint32_t imu_lag;       /* ticks emitted whose IMU answer had not arrived (seq - imu_updates) when this
                               tick was: how many ticks old the MPU6050 registers were (0 in lock-step) */
};
struct stats_msg {
    char tag;               /* 's' */
    uint8_t pad[3];
    uint32_t loops, sample_loops;
    uint64_t loop_cycles_sum, loop_cycles_max;
    uint64_t sample_cycles_sum, sample_cycles_max;
    uint64_t idle_cycles_max;
    uint32_t slips;          /* times the AVR fell > 50 ms behind the wall clock and slipped */
    uint32_t hist[64];       /* sample iterations of loop() by length, 1024-cycle bins (last: longer) */
};
#pragma pack(pop)

static int write_full(int fd, const void *buf, size_t n)
{
    const uint8_t *p = (const uint8_t *)buf;
    while (n) {
        ssize_t w = write(fd, p, n);
        if (w <= 0) {
            if (w < 0 && errno == EINTR) continue;
            return -1;
        }
        p += w;
        n -= (size_t)w;
    }
    return 0;
}

/* loop() profiling */
static uint32_t loop_addr;
static uint16_t watch_addr[4];
static int n_watch;
static avr_cycle_count_t loop_start;
static uint32_t twi_at_loop_start;
static struct stats_msg stats = {'s', {0, 0, 0}, 0, 0, 0, 0, 0, 0, 0, 0, {0}};
static mpu6050_t mpu[N_IMU];

static void profile(avr_t *avr)
{
    uint32_t twi = mpu[0].reads + mpu[1].reads + mpu[0].writes + mpu[1].writes;
    if (loop_start) {
        uint64_t c = avr->cycle - loop_start;
        stats.loops++;
        stats.loop_cycles_sum += c;
        if (c > stats.loop_cycles_max) stats.loop_cycles_max = c;
        if (twi != twi_at_loop_start) {
            stats.sample_loops++;
            stats.hist[c / 1024 < 63 ? c / 1024 : 63]++;
            stats.sample_cycles_sum += c;
            if (c > stats.sample_cycles_max) stats.sample_cycles_max = c;
        } else if (c > stats.idle_cycles_max) {
            stats.idle_cycles_max = c;
        }
    }
    loop_start = avr->cycle;
    twi_at_loop_start = twi;
}

/* ---------------------------------------------------------------- commands from the host */
static uint8_t cmd_buf[4096];
static size_t cmd_len;
static uint32_t imu_updates, resets, slips;
static int quit_code;

/* Length of the complete command at the start of cmd_buf, 0 if incomplete, -1 if unknown. */
static long command_length(void)
{
    if (cmd_len == 0) return 0;
    switch (cmd_buf[0]) {
    case 'I': return cmd_len >= 1 + 4 * 6 * N_IMU ? 1 + 4 * 6 * N_IMU : 0;
    case 'P': return cmd_len >= 5 ? 5 : 0;
    case 'W': {
        size_t n;
        if (cmd_len < 5) return 0;
        n = 5 + (size_t)(cmd_buf[3] | cmd_buf[4] << 8);
        if (n > sizeof cmd_buf) return -1;
        return cmd_len >= n ? (long)n : 0;
    }
    case 'R': case 'S': case 'Q': return 1;
    default: return -1;
    }
}

/* Read what stdin has (blocking if `wait`), run every complete command.  -1: quit (quit_code). */
static int poll_commands(avr_t *avr, int wait)
{
    ssize_t r;
    long n;
    int i;
    if (wait) {
        fcntl(0, F_SETFL, fcntl(0, F_GETFL) & ~O_NONBLOCK);
    }
    r = read(0, cmd_buf + cmd_len, sizeof cmd_buf - cmd_len);
    if (wait) fcntl(0, F_SETFL, fcntl(0, F_GETFL) | O_NONBLOCK);
    if (r == 0) {
        quit_code = 0; /* host closed the pipe */
        return -1;
    }
    if (r > 0) cmd_len += (size_t)r;
    while ((n = command_length()) > 0) {
        const uint8_t *c = cmd_buf;
        uint16_t addr = (uint16_t)(c[1] | c[2] << 8), len = (uint16_t)(c[3] | c[4] << 8);
        switch (c[0]) {
        case 'I': {
            float phys[6 * N_IMU];
            memcpy(phys, c + 1, sizeof phys);
            for (i = 0; i < N_IMU; ++i) mpu_set(&mpu[i], phys + 6 * i);
            imu_updates++;
            break;
        }
        case 'P': case 'W':
            if ((uint32_t)addr + len > avr->ramend + 1u) {
                fprintf(stderr, "harness: address range 0x%x+%u outside data space\n", addr, len);
                quit_code = 2;
                return -1;
            }
            if (c[0] == 'W') {
                memcpy(avr->data + addr, c + 5, len);
            } else {
                uint8_t head[3] = {'p', (uint8_t)(len & 0xFF), (uint8_t)(len >> 8)};
                if (write_full(1, head, 3) != 0 || write_full(1, avr->data + addr, len) != 0) {
                    quit_code = 0;
                    return -1;
                }
            }
            break;
        case 'R':
            avr_reset(avr);
            resets++;
            loop_start = 0;
            break;
        case 'S':
            stats.slips = slips;
            if (write_full(1, &stats, sizeof stats) != 0) {
                quit_code = 0;
                return -1;
            }
            break;
        case 'Q':
            quit_code = 0;
            return -1;
        }
        memmove(cmd_buf, cmd_buf + n, cmd_len - (size_t)n);
        cmd_len -= (size_t)n;
    }
    if (n < 0) {
        fprintf(stderr, "harness: unknown command 0x%02x\n", cmd_buf[0]);
        quit_code = 2;
        return -1;
    }
    return 0;
}

static double now_s(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}

static void usage(void)
{
    fprintf(stderr, "usage: harness FIRMWARE.elf [--speed S] [--tick-us US] [--io-us US] [--lockstep | --max-lag N] [--host-gate-us G] [--tcp] [--loop ADDR] [--watch ADDR]...\n");
    exit(2);
}

int main(int argc, char **argv)
{
    elf_firmware_t fw;
    avr_t *avr;
    double speed = 1.0;
    uint32_t tick_us = 1000, io_us = 250, seq = 0, max_lag = 4, gate_us = 0;
    int tcp = 0;
    const char *elf = NULL;
    int i;
    for (i = 1; i < argc; ++i) {
        if (!strcmp(argv[i], "--speed") && i + 1 < argc)
            speed = atof(argv[++i]);
        else if (!strcmp(argv[i], "--tick-us") && i + 1 < argc)
            tick_us = (uint32_t)strtoul(argv[++i], NULL, 0);
        else if (!strcmp(argv[i], "--io-us") && i + 1 < argc)
            io_us = (uint32_t)strtoul(argv[++i], NULL, 0);
        else if (!strcmp(argv[i], "--watch") && i + 1 < argc && n_watch < 4)
            watch_addr[n_watch++] = (uint16_t)strtoul(argv[++i], NULL, 0);
        else if (!strcmp(argv[i], "--host-gate-us") && i + 1 < argc)
            gate_us = (uint32_t)strtoul(argv[++i], NULL, 0);
        else if (!strcmp(argv[i], "--tcp"))
            tcp = 1;
        else if (!strcmp(argv[i], "--lockstep"))
            max_lag = 0;
        else if (!strcmp(argv[i], "--max-lag") && i + 1 < argc)
            max_lag = (uint32_t)strtoul(argv[++i], NULL, 0);
        else if (!strcmp(argv[i], "--loop") && i + 1 < argc)
            loop_addr = (uint32_t)strtoul(argv[++i], NULL, 0);
        else if (argv[i][0] == '-')
            usage();
        else
            elf = argv[i];
    }
    if (!elf || tick_us == 0 || io_us == 0 || speed < 0) usage();
    signal(SIGPIPE, SIG_IGN);
    fcntl(0, F_SETFL, fcntl(0, F_GETFL) | O_NONBLOCK);
    memset(&fw, 0, sizeof fw);
    if (elf_read_firmware(elf, &fw) != 0) {
        fprintf(stderr, "harness: cannot read %s\n", elf);
        return 2;
    }
    avr = avr_make_mcu_by_name("atmega328p");
    if (!avr) {
        fprintf(stderr, "harness: simavr has no atmega328p\n");
        return 2;
    }
    avr_init(avr);
    avr->frequency = F_CPU;
    avr->log = 0;
    avr_load_firmware(avr, &fw);
    for (i = 0; i < n_watch; ++i) {
        if (watch_addr[i] > avr->ramend) {
            fprintf(stderr, "harness: --watch 0x%x outside data space\n", watch_addr[i]);
            return 2;
        }
    }
    for (i = 0; i < N_IMU; ++i) mpu_attach(avr, &mpu[i], (uint8_t)(0x68 + i));
    uart_attach(avr, tcp);
    {
        uint8_t hello[68];
        uint32_t v = HARNESS_VERSION;
        memset(hello, 0, sizeof hello);
        hello[0] = 'H';
        memcpy(hello + 1, &v, 3); /* version, 3 bytes little-endian is plenty */
        memcpy(hello + 4, pty_name, strnlen(pty_name, 63));
        if (write_full(1, hello, sizeof hello) != 0) return 1;
    }
    const avr_cycle_count_t tick_cycles = (avr_cycle_count_t)tick_us * (F_CPU / 1000000UL);
    const avr_cycle_count_t io_cycles = io_us * (F_CPU / 1000000UL); /* pty, commands and pacing */
    avr_cycle_count_t next_tick = tick_cycles, next_io = io_cycles;
    double wall0 = now_s();
    avr_cycle_count_t cycle0 = 0;
    for (;;) {
        int state = avr_run(avr);
        if (loop_addr && avr->pc == loop_addr) profile(avr);
        if (state == cpu_Done || state == cpu_Crashed) {
            fprintf(stderr, "harness: AVR stopped (state %d) at pc 0x%04x\n", state, avr->pc);
            return 3;
        }
        if (avr->cycle >= next_io) {
            next_io += io_cycles;
            pty_pump(avr);
            if (poll_commands(avr, 0) < 0) return quit_code;
            if (gate_us && n_watch && avr->data[watch_addr[0]] &&
                avr->cycle - last_rx_cycle > (avr_cycle_count_t)gate_us * (F_CPU / 1000000UL)) {
                /* --host-gate-us: wait for the host (its bytes reset last_rx_cycle in pty_pump) */
                struct timespec ts = {0, 200000};
                while (avr->cycle - last_rx_cycle > (avr_cycle_count_t)gate_us * (F_CPU / 1000000UL) &&
                       avr->data[watch_addr[0]]) {
                    nanosleep(&ts, NULL);
                    pty_pump(avr);
                    if (poll_commands(avr, 0) < 0) return quit_code;
                }
                wall0 = now_s(); /* the device clock stood still with the host */
                cycle0 = avr->cycle;
            }
            if (speed > 0) {
                double target = wall0 + (double)(avr->cycle - cycle0) / (double)F_CPU / speed;
                double ahead = target - now_s();
                if (ahead > 1e-3) {      /* sleep in >= 1 ms pieces: fewer syscalls */
                    struct timespec ts = {0, (long)(ahead * 1e9)};
                    nanosleep(&ts, NULL);
                } else if (ahead < -0.05) { /* far behind (descheduled): slip instead of racing */
                    wall0 = now_s();
                    cycle0 = avr->cycle;
                    slips++;
                }
            }
        }
        if (avr->cycle >= next_tick) {
            struct tick_msg t;
            motors_t mo;
            next_tick += tick_cycles;
            read_motors(avr, &mo);
            memset(&t, 0, sizeof t);
            t.tag = 'T';
            t.state = (uint8_t)state;
            t.seq = seq++;
            t.cycle = avr->cycle;
            for (i = 0; i < N_IMU; ++i) {
                t.mode[i] = mo.mode[i];
                t.duty[i] = mo.duty[i];
                t.mpu_reads[i] = mpu[i].reads;
            }
            t.last_rx_cycle = last_rx_cycle;
            t.rx_bytes = rx_bytes;
            t.tx_bytes = tx_bytes;
            t.tx_dropped = tx_dropped;
            t.resets = resets;
            for (i = 0; i < n_watch; ++i) t.watch[i] = avr->data[watch_addr[i]];
            t.imu_lag = seq - 1 - imu_updates;
            if (write_full(1, &t, sizeof t) != 0) return 0; /* host gone */
            if (seq - imu_updates > max_lag) {
                /* the physics is more than --max-lag ticks behind: wait for it (0 = lock-step:
                   deterministic, but each tick then costs a round trip) */
                while (seq - imu_updates > max_lag)
                    if (poll_commands(avr, 1) < 0) return quit_code;
                if (speed > 0 && now_s() - (wall0 + (double)(avr->cycle - cycle0) / (double)F_CPU / speed) > 0.05) {
                    wall0 = now_s(); /* the physics side was slow: slip */
                    cycle0 = avr->cycle;
                    slips++;
                }
            }
        }
    }
}
