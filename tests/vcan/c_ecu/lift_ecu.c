/* lift_ecu.c - a small lift controller as an ECU team would write it: C, a raw SocketCAN
 * socket, and the pack/unpack code cantools generates from the bench's DBC
 * (python -m cantools generate_c_source forklift.dbc: forklift.h, forklift.c).
 *
 * It reads FL_Sensors (the fork position in ADC counts, the bench tick) and FL_Drive, and on
 * every tick sends one FL_Cmd with its own E2E: CRC-8/SAE-J1850 (poly 0x1D, init 0xFF, xor
 * 0xFF) over the frame id (2 bytes, little endian) and bytes 1..3 in byte 0, a 4-bit alive
 * counter in byte 1. Cycle: lift at a constant speed reference with the valve open until the
 * position is within tol of the target, stand still for settle ticks, close the valve and
 * hold for hold ticks, then linger (speed 0, valve closed) and exit.
 *
 *   lift_ecu --channel vcan0 --target M --scale S --offset O [--speed W] [--tol M]
 *            [--settle N] [--hold N] [--linger N] [--wait S]
 *   lift_ecu --selftest      the payloads of a few commands, for the host-side check
 *
 * position [m] = offset + scale * counts (the channel's calibration, given by the caller).
 * Prints one line "C_ECU_RESULT {json}" at the end.
 */
#include <errno.h>
#include <net/if.h>
#include <poll.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/ioctl.h>
#include <sys/socket.h>
#include <time.h>
#include <unistd.h>

#include <linux/can.h>
#include <linux/can/raw.h>

#include "forklift.h"

static uint8_t crc8_j1850(const uint8_t *p, size_t n, uint8_t c)
{
    for (size_t i = 0; i < n; i++) {
        c ^= p[i];
        for (int b = 0; b < 8; b++)
            c = (c & 0x80) ? (uint8_t)((c << 1) ^ 0x1D) : (uint8_t)(c << 1);
    }
    return c;
}

/* FL_Cmd payload: signals by the generated code, then counter and CRC */
static int pack_cmd(uint8_t out[FORKLIFT_FL_CMD_LENGTH], double speed, int valve, unsigned counter)
{
    struct forklift_fl_cmd_t m;
    forklift_fl_cmd_init(&m);
    m.speed_ref = forklift_fl_cmd_speed_ref_encode(speed);
    m.valve_open = forklift_fl_cmd_valve_open_encode(valve ? 1.0 : 0.0);
    m.alive_counter = (uint8_t)(counter & 0x0F);
    m.crc = 0;
    int n = forklift_fl_cmd_pack(out, &m, FORKLIFT_FL_CMD_LENGTH);
    if (n != FORKLIFT_FL_CMD_LENGTH)
        return -1;
    uint8_t id[2] = {FORKLIFT_FL_CMD_FRAME_ID & 0xFF, (FORKLIFT_FL_CMD_FRAME_ID >> 8) & 0xFF};
    uint8_t c = crc8_j1850(id, 2, 0xFF);
    c = crc8_j1850(out + 1, FORKLIFT_FL_CMD_LENGTH - 1, c);
    out[0] = c ^ 0xFF;
    return n;
}

static double now_s(void)
{
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return t.tv_sec + t.tv_nsec * 1e-9;
}

static int selftest(void)
{
    const double speeds[] = {-471.0, -12.34, 0.0, 55.55, 471.0, 100.0};
    for (unsigned i = 0; i < sizeof speeds / sizeof speeds[0]; i++) {
        uint8_t p[FORKLIFT_FL_CMD_LENGTH];
        if (pack_cmd(p, speeds[i], (int)(i % 2), i + 3) < 0)
            return 1;
        printf("SELFTEST %.6f %u %u ", speeds[i], i % 2, (i + 3) & 0x0F);
        for (unsigned k = 0; k < sizeof p; k++)
            printf("%02x", p[k]);
        printf("\n");
    }
    return 0;
}

int main(int argc, char **argv)
{
    const char *channel = "vcan0";
    double target = 0.1, scale = 0.0, offset = 0.0, speed = 100.0, tol = 0.005, wait_s = 120;
    long settle = 200, hold = 300, linger = 100;
    for (int i = 1; i < argc; i++) {
        const char *a = argv[i];
        const char *v = i + 1 < argc ? argv[i + 1] : NULL;
        if (!strcmp(a, "--selftest"))
            return selftest();
        if (v == NULL) {
            fprintf(stderr, "lift_ecu: %s: missing value\n", a);
            return 2;
        }
        if (!strcmp(a, "--channel")) channel = v;
        else if (!strcmp(a, "--target")) target = atof(v);
        else if (!strcmp(a, "--scale")) scale = atof(v);
        else if (!strcmp(a, "--offset")) offset = atof(v);
        else if (!strcmp(a, "--speed")) speed = atof(v);
        else if (!strcmp(a, "--tol")) tol = atof(v);
        else if (!strcmp(a, "--settle")) settle = atol(v);
        else if (!strcmp(a, "--hold")) hold = atol(v);
        else if (!strcmp(a, "--linger")) linger = atol(v);
        else if (!strcmp(a, "--wait")) wait_s = atof(v);
        else {
            fprintf(stderr, "lift_ecu: %s: unknown option\n", a);
            return 2;
        }
        i++;
    }
    if (scale <= 0) {
        fprintf(stderr, "lift_ecu: --scale: give the position channel's metres per count\n");
        return 2;
    }
    int s = socket(PF_CAN, SOCK_RAW, CAN_RAW);
    if (s < 0) {
        perror("lift_ecu: socket");
        return 2;
    }
    struct ifreq ifr;
    memset(&ifr, 0, sizeof ifr);
    strncpy(ifr.ifr_name, channel, IFNAMSIZ - 1);
    if (ioctl(s, SIOCGIFINDEX, &ifr) < 0) {
        perror("lift_ecu: SIOCGIFINDEX");
        return 2;
    }
    struct can_filter flt[2] = {{FORKLIFT_FL_SENSORS_FRAME_ID, CAN_SFF_MASK | CAN_EFF_FLAG | CAN_RTR_FLAG},
                                {FORKLIFT_FL_DRIVE_FRAME_ID, CAN_SFF_MASK | CAN_EFF_FLAG | CAN_RTR_FLAG}};
    setsockopt(s, SOL_CAN_RAW, CAN_RAW_FILTER, flt, sizeof flt);
    struct sockaddr_can addr;
    memset(&addr, 0, sizeof addr);
    addr.can_family = AF_CAN;
    addr.can_ifindex = ifr.ifr_ifindex;
    if (bind(s, (struct sockaddr *)&addr, sizeof addr) < 0) {
        perror("lift_ecu: bind");
        return 2;
    }

    enum { LIFT, SETTLE, HOLD, LINGER, DONE } phase = LIFT;
    const char *names[] = {"lift", "settle", "hold", "linger", "done"};
    long rx_sensors = 0, rx_drive = 0, tx = 0, tx_failed = 0, ticks = 0, gaps = 0, bad_dlc = 0;
    long in_phase = 0, safe_ticks = 0;
    int have_tick = 0;
    unsigned last_tick = 0, counter = 0;
    double x = 0.0, top = -1.0, hold_end = -1.0, last_rx = now_s();
    int bench_state = -1;
    while (phase != DONE) {
        struct pollfd pfd = {s, POLLIN, 0};
        int r = poll(&pfd, 1, 200);
        if (r == 0) {
            if (now_s() - last_rx > wait_s) {
                fprintf(stderr, "lift_ecu: no frame from the bench for %.0f s\n", wait_s);
                break;
            }
            continue;
        }
        if (r < 0) {
            if (errno == EINTR)
                continue;
            perror("lift_ecu: poll");
            break;
        }
        struct can_frame f;
        if (read(s, &f, sizeof f) != (ssize_t)sizeof f)
            continue;
        last_rx = now_s();
        if (f.can_id == FORKLIFT_FL_DRIVE_FRAME_ID) {
            struct forklift_fl_drive_t d;
            if (f.can_dlc != FORKLIFT_FL_DRIVE_LENGTH || forklift_fl_drive_unpack(&d, f.data, f.can_dlc)) {
                bad_dlc++;
                continue;
            }
            rx_drive++;
            bench_state = d.bench_state;
            continue;
        }
        if (f.can_id != FORKLIFT_FL_SENSORS_FRAME_ID)
            continue;
        struct forklift_fl_sensors_t m;
        if (f.can_dlc != FORKLIFT_FL_SENSORS_LENGTH || forklift_fl_sensors_unpack(&m, f.data, f.can_dlc)) {
            bad_dlc++;
            continue;
        }
        rx_sensors++;
        if (have_tick) {
            unsigned d = (unsigned)(m.tick - last_tick) & 0xFFFF;
            if (d == 0)
                continue;
            gaps += d - 1;
        }
        have_tick = 1;
        last_tick = m.tick;
        ticks++;
        if (bench_state == 1)
            safe_ticks++;
        x = offset + scale * m.x_fork;
        double w = 0.0;
        int valve = 0;
        in_phase++;
        switch (phase) {
        case LIFT:
            w = speed;
            valve = 1;
            if (x >= target - tol) {
                phase = SETTLE;
                in_phase = 0;
                w = 0.0;
            }
            break;
        case SETTLE:
            valve = 1;
            if (in_phase >= settle) {
                top = x;
                phase = HOLD;
                in_phase = 0;
                valve = 0;
            }
            break;
        case HOLD:
            if (in_phase >= hold) {
                hold_end = x;
                phase = LINGER;
                in_phase = 0;
            }
            break;
        case LINGER:
            if (in_phase >= linger)
                phase = DONE;
            break;
        default:
            break;
        }
        struct can_frame c;
        memset(&c, 0, sizeof c);
        c.can_id = FORKLIFT_FL_CMD_FRAME_ID;
        c.can_dlc = FORKLIFT_FL_CMD_LENGTH;
        pack_cmd(c.data, w, valve, counter);
        counter = (counter + 1) & 0x0F;
        if (write(s, &c, sizeof c) == (ssize_t)sizeof c)
            tx++;
        else
            tx_failed++;
    }
    close(s);
    printf("C_ECU_RESULT {\"phase\": \"%s\", \"top\": %.6f, \"hold_end\": %.6f, \"target\": %.6f, "
           "\"sensor_frames\": %ld, \"drive_frames\": %ld, \"commands_sent\": %ld, "
           "\"send_failed\": %ld, \"ticks\": %ld, \"tick_gaps\": %ld, \"bad_frames\": %ld, "
           "\"safe_ticks\": %ld}\n",
           names[phase], top, hold_end, target, rx_sensors, rx_drive, tx, tx_failed, ticks, gaps,
           bad_dlc, safe_ticks);
    fflush(stdout);
    return phase == DONE ? 0 : 1;
}
