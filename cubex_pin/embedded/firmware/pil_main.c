/*
 * pil_main.c -- processor-in-the-loop firmware: the exported controller on the MCU.
 *
 * In PIL the payloads keep their roles of docs/protocol.md (SENSOR_SAMPLE carries
 * the raw sensor samples, CURRENT_COMMAND the motor currents) but the two ends
 * swap jobs: the HOST plays the cube's sensors and motors (a simulated plant) and
 * sends SENSOR_SAMPLEs; this MCU plays the controller: it runs the exported
 * estimator + MPC + safety (cubex_controller_step, float32 on the Cortex-M4F) on
 * every sample and answers with one CURRENT_COMMAND.
 *
 *   host                                   MCU (this file)
 *   HELLO(role host)            -->
 *                               <--        HELLO(role MCU, "cubex-pil")
 *   CONFIG(id, Ts, limits)      -->        (re-initializes the controller)
 *                               <--        STATUS(config_id, CONFIGURED)
 *   SENSOR_SAMPLE(seq n)        -->        cubex_controller_step
 *                               <--        CURRENT_COMMAND(sample_seq n, ARM if applied)
 *   HEARTBEAT                   -->
 *                               <--        STATUS(counters)
 *
 * The command's ARM bit says the controller applied its currents
 * (CUBEX_OK); any other return (not armed yet, stale, latched safety trip,
 * estimator fault, diverged solve) sends 0 A without ARM.  Each step's work is
 * measured with hal_counter() (instructions under QEMU -icount shift=0, core
 * cycles on hardware) around cubex_controller_step only -- not the serial I/O --
 * and reported on the debug console (semihosting), one line per sample:
 *
 *   PIL seq=<n> count=<instructions> status=<ret> solver=<s> iter=<k> trip=<t> clip=<c>
 *
 * Corrupt frames are counted by the receiver (proto.c) and never acted on;
 * SENSOR_SAMPLEs before a CONFIG are ignored. A CONFIG
 * that fails its range checks is a field error of the receiver and never arrives
 * here (so no CONFIG_REJECTED STATUS: the host sees no CONFIGURED reply).
 *
 * Built with -DPIL_HOST_LIBRARY this file is the host reference of
 * cubex_pin/embedded/pil.py instead: no main(), the board replaced by byte buffers
 * (pil_host_reset, pil_host_feed, pil_host_take), so that the host runs the same
 * message handling around the same controller.
 */
#include <stdint.h>

#include "cubex_controller.h"
#include "hal.h"
#include "proto.h"

#define PIL_FW_NAME "cubex-pil"
#define PIL_SYSCLK_HZ 168000000u /* the cube's STM32F407 (thesis 5.2); QEMU ignores it */

static cubex_controller controller;
static proto_rx rx;
static proto_config config;
static int configured;
static int armed;
static int latched;
static int version_mismatch; /* the host's HELLO had another major: refuse to run */
static uint32_t command_seq;
static uint32_t overruns;
static uint16_t last_flags;

static void send(const proto_msg *msg)
{
    uint8_t wire[PROTO_MAX_WIRE];
    size_t n = proto_encode(msg, wire);
    if (n > 0)
        hal_serial_write(wire, n);
}

static uint16_t status_flags(void)
{
    uint16_t f = 0;
    if (configured)
        f |= PROTO_FLAG_CONFIGURED;
    if (armed)
        f |= PROTO_FLAG_ARMED;
    if (latched || version_mismatch)
        f |= PROTO_FLAG_FAULT;
    return f;
}

static void send_status(void)
{
    proto_msg m;
    m.type = PROTO_STATUS;
    m.u.status.t_us = hal_time_us();
    /* a latched safety trip of the controller is no link fault: FAULT flag only,
     * the trip code goes to the debug console */
    m.u.status.fault = version_mismatch ? PROTO_FAULT_VERSION_MISMATCH : PROTO_FAULT_NONE;
    m.u.status.flags = status_flags();
    m.u.status.config_id = configured ? config.config_id : 0;
    m.u.status.rx_frames_ok = rx.stats.frames_ok;
    m.u.status.crc_errors = rx.stats.crc_errors;
    m.u.status.cobs_errors = rx.stats.cobs_errors;
    m.u.status.other_errors = proto_other_errors(&rx.stats);
    m.u.status.watchdog_trips = 0;
    m.u.status.overruns = overruns;
    send(&m);
    last_flags = m.u.status.flags;
}

static void send_hello(void)
{
    static const char name[] = PIL_FW_NAME;
    proto_msg m;
    size_t k;
    m.type = PROTO_HELLO;
    m.u.hello.protocol_major = PROTO_MAJOR;
    m.u.hello.protocol_minor = PROTO_MINOR;
    m.u.hello.role = PROTO_ROLE_MCU;
    m.u.hello.fw_version[0] = 1;
    m.u.hello.fw_version[1] = 0;
    m.u.hello.fw_version[2] = 0;
    m.u.hello.build_id = 0;
    for (k = 0; k < 12; ++k)
        m.u.hello.device_uid[k] = 0;
    for (k = 0; k < sizeof m.u.hello.fw_name; ++k)
        m.u.hello.fw_name[k] = k < sizeof name ? name[k] : '\0';
    m.u.hello.n_imus = CUBEX_N_IMU;
    m.u.hello.n_wheels = CUBEX_N_WHEELS;
    m.u.hello.sysclk_hz = PIL_SYSCLK_HZ;
    m.u.hello.timer_hz = 1000000u;
    send(&m);
}

/* A current in A to int16 mA, rounded to nearest and clamped to the configured
 * limit (the MCU's last line of defence, protocol.md 5.4). */
static int16_t to_mA(cubex_real_t amps, uint16_t limit_mA)
{
    float mA = (float)amps * 1000.0f;
    int32_t v;
    if (!(mA == mA))
        return 0; /* NaN: never expected (the controller writes finite values) */
    if (mA > (float)limit_mA)
        return (int16_t)limit_mA;
    if (mA < -(float)limit_mA)
        return (int16_t)(-(int32_t)limit_mA);
    v = (int32_t)(mA >= 0.0f ? mA + 0.5f : mA - 0.5f);
    return (int16_t)v;
}

#define LINE_BYTES 160

/* decimal digits of v into buf (>= 11 bytes); no stdio, so that newlib's printf stays
 * out of the flash figure and the file builds for the host as it is */
static char *fmt_u32(char *buf, uint32_t v)
{
    char tmp[11];
    size_t n = 0, k;
    do {
        tmp[n++] = (char)('0' + v % 10u);
        v /= 10u;
    } while (v != 0u);
    for (k = 0; k < n; ++k)
        buf[k] = tmp[n - 1 - k];
    buf[n] = '\0';
    return buf;
}

static void append(char *line, size_t *n, const char *text)
{
    while (*text != '\0' && *n + 2 < LINE_BYTES)
        line[(*n)++] = *text++;
}

static void append_field(char *line, size_t *n, const char *name, int32_t value)
{
    char num[12];
    append(line, n, name);
    if (value < 0) {
        append(line, n, "-");
        append(line, n, fmt_u32(num, (uint32_t)(-(value + 1)) + 1u));
    } else {
        append(line, n, fmt_u32(num, (uint32_t)value));
    }
}

static void print_step(uint32_t seq, uint32_t count, int ret, const cubex_step_info *info)
{
    char line[LINE_BYTES];
    char num[12];
    size_t n = 0;
    append(line, &n, "PIL seq=");
    append(line, &n, fmt_u32(num, seq));
    append(line, &n, " count=");
    append(line, &n, fmt_u32(num, count));
    append_field(line, &n, " status=", ret);
    append_field(line, &n, " solver=", info->solver_status);
    append_field(line, &n, " iter=", info->mpc_iterations);
    append_field(line, &n, " trip=", info->safety_trip);
    append_field(line, &n, " clip=", info->clipped);
    line[n++] = '\n';
    line[n] = '\0';
    hal_debug_print(line);
}

static void on_sample(const proto_sensor_sample *p)
{
    cubex_sample s;
    cubex_step_info info;
    cubex_real_t amps[CUBEX_NU];
    proto_msg m;
    uint32_t t0, count;
    int ret, k, j;
    if (!configured || version_mismatch)
        return; /* no CONFIG yet, or a host of another protocol major: nothing to run */
    s.seq = p->seq;
    s.t_us = p->t_us;
    for (k = 0; k < CUBEX_N_IMU; ++k) {
        for (j = 0; j < 3; ++j) {
            s.accel[k][j] = p->imu[k].accel[j];
            s.gyro[k][j] = p->imu[k].gyro[j];
        }
        s.temperature[k] = p->imu[k].temperature;
    }
    for (k = 0; k < CUBEX_N_WHEELS; ++k) {
        s.encoder_counts[k] = p->encoder_counts[k];
        s.current_mA[k] = p->current_mA[k];
    }
    s.flags = p->flags;

    t0 = hal_counter();
    ret = cubex_controller_step(&controller, &s, amps, &info);
    count = hal_counter() - t0; /* modular: correct across one wrap */
    /* a period's work beyond Ts at one instruction (cycle) per clock */
    if ((uint64_t)count > (uint64_t)config.Ts_us * (PIL_SYSCLK_HZ / 1000000u))
        overruns++;

    armed = ret == CUBEX_OK;
    latched = ret == CUBEX_LATCHED;
    m.type = PROTO_CURRENT_COMMAND;
    m.u.command.seq = command_seq++;
    m.u.command.sample_seq = p->seq;
    for (k = 0; k < PROTO_N_WHEELS; ++k)
        m.u.command.current_mA[k] =
            (armed && k < CUBEX_NU) ? to_mA(amps[k], config.current_limit_mA) : 0;
    m.u.command.flags = armed ? PROTO_CMD_ARM : 0;
    /* the console line first: when the host has the command, it has the line too */
    print_step(p->seq, count, ret, &info);
    send(&m);
    if (status_flags() != last_flags)
        send_status(); /* "immediately when the flags change" (protocol.md 5.6) */
}

static void on_message(const proto_msg *m)
{
    switch (m->type) {
    case PROTO_HELLO:
        /* protocol.md 6: another major is reported (our HELLO carries our version) and
         * latched until a HELLO of our major; meanwhile the controller never runs */
        version_mismatch = m->u.hello.protocol_major != PROTO_MAJOR;
        send_hello();
        break;
    case PROTO_CONFIG:
        /* the receiver delivers only a CONFIG whose fields passed their range checks */
        config = m->u.config;
        configured = 1;
        armed = latched = 0;
        cubex_controller_init(&controller); /* a new run starts from scratch */
        send_status();
        break;
    case PROTO_SENSOR_SAMPLE:
        on_sample(&m->u.sample);
        break;
    case PROTO_HEARTBEAT:
        send_status();
        break;
    default:
        break; /* CURRENT_COMMAND and STATUS are the MCU's own messages in PIL */
    }
}

#ifdef PIL_HOST_LIBRARY
/* The same file as a host library: the reference loop of cubex_pin/embedded/pil.py
 * runs this very on_message on the host (cc, float32), so that the target and the
 * host differ only in compiler, libm and FPU. The board is two byte buffers; the
 * instruction counter reads 0. */
#define HOST_BUFFER_BYTES 4096
static uint8_t host_out[HOST_BUFFER_BYTES];
static size_t host_out_n;
static char host_console[HOST_BUFFER_BYTES];
static size_t host_console_n;

uint32_t hal_counter(void) { return 0u; }
uint32_t hal_time_us(void) { return 0u; }

void hal_serial_write(const uint8_t *buf, size_t len)
{
    size_t k;
    for (k = 0; k < len && host_out_n < HOST_BUFFER_BYTES; ++k)
        host_out[host_out_n++] = buf[k];
}

void hal_debug_print(const char *text)
{
    while (*text != '\0' && host_console_n < HOST_BUFFER_BYTES)
        host_console[host_console_n++] = *text++;
}

/* Power-on: a fresh receiver, controller and state. */
void pil_host_reset(void)
{
    proto_rx_init(&rx);
    cubex_controller_init(&controller);
    configured = armed = latched = version_mismatch = 0;
    command_seq = overruns = 0;
    last_flags = 0;
    host_out_n = host_console_n = 0;
}

/* The bytes the host "sent"; returns how many bytes of answers are waiting. */
size_t pil_host_feed(const uint8_t *data, size_t n)
{
    proto_msg msg;
    size_t k;
    for (k = 0; k < n; ++k)
        if (proto_rx_feed(&rx, data[k], &msg))
            on_message(&msg);
    return host_out_n;
}

/* Move the answers (serial bytes, console text) out; returns their lengths. */
size_t pil_host_take(uint8_t *serial, size_t serial_max, char *console, size_t console_max,
                     size_t *console_n)
{
    size_t n = host_out_n < serial_max ? host_out_n : serial_max, k;
    for (k = 0; k < n; ++k)
        serial[k] = host_out[k];
    *console_n = host_console_n < console_max ? host_console_n : console_max;
    for (k = 0; k < *console_n; ++k)
        console[k] = host_console[k];
    host_out_n = host_console_n = 0;
    return n;
}
#else
int main(void)
{
    uint8_t buf[64];
    proto_msg msg;
    char num[12];
    size_t n, k;
    hal_init();
    proto_rx_init(&rx);
    cubex_controller_init(&controller);
    hal_debug_print("PIL boot counter=");
    hal_debug_print(hal_counter_unit());
    hal_debug_print(" sizeof(cubex_controller)=");
    hal_debug_print(fmt_u32(num, (uint32_t)sizeof controller));
    hal_debug_print("\n");
    send_hello(); /* at boot (protocol.md 5.1); lost if nobody listens yet */
    for (;;) {
        n = hal_serial_read(buf, sizeof buf);
        for (k = 0; k < n; ++k)
            if (proto_rx_feed(&rx, buf[k], &msg))
                on_message(&msg);
    }
}
#endif /* PIL_HOST_LIBRARY */
