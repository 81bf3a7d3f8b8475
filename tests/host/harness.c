/* Host harness for the firmware's pure-logic modules (agent, qlearn, explore, fixmath, proto), compiled with
 * gcc by tests/test_firmware_host.py. Reads one command per line on stdin, answers one line on stdout:
 *   C <28 hex digits>          CONFIG payload           -> "ok" or "nak <reason>"
 *   M <mode>                   agent_set_mode
 *   S <cell> <prox> <flags> <energy>   one SENSOR step  -> "<action> <reward> <rewarded>"
 *   Q <cell> <action> <value>  set Q;  N <cell> <action> <n>  set a visit count;  B <cell> <mask>
 *   K <clock>                  set the exploration clock
 *   D                          dump: "<clock> <prng>" then Q, n, blocked of every configured cell
 *   F <hex bytes>              feed bytes to the frame parser -> one line per event, then "end"
 *   T                          inter-byte timeout -> "error <reason> <type> <seq>" or "none"
 *   P <type> <seq> <hex payload>  build a frame      -> hex
 * Bad input is answered "bad <what>" and the harness goes on (the Python side fails the test). */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "agent.h"
#include "explore.h"
#include "proto.h"
#include "qlearn.h"

#define LINE_MAX_LEN 4096

static int hex_bytes(const char *s, uint8_t *out, int max)
{
    int n = 0;
    unsigned v;
    while (*s == ' ')
        s++;
    while (s[0] && s[0] != '\n' && s[1] && n < max) {
        if (sscanf(s, "%2x", &v) != 1)
            return -1;
        out[n++] = (uint8_t)v;
        s += 2;
    }
    return n;
}

static void print_hex(const uint8_t *p, int n)
{
    for (int i = 0; i < n; i++)
        printf("%02x", p[i]);
}

int main(void)
{
    static char line[LINE_MAX_LEN];
    static uint8_t buf[LINE_MAX_LEN / 2];
    int a, b, c, d, n;

    explore_init();
    while (fgets(line, sizeof line, stdin)) {
        switch (line[0]) {
        case 'C':
            if (hex_bytes(line + 1, buf, CONFIG_LEN) != CONFIG_LEN) {
                puts("bad config");
                break;
            }
            n = agent_configure(buf);
            if (n)
                printf("nak %d\n", n);
            else
                puts("ok");
            break;
        case 'M':
            if (sscanf(line + 1, "%d", &a) != 1) {
                puts("bad mode");
                break;
            }
            agent_set_mode((uint8_t)a);
            puts("ok");
            break;
        case 'S':
            if (sscanf(line + 1, "%d %d %d %d", &a, &b, &c, &d) != 4) {
                puts("bad sensor");
                break;
            }
            proto_rx_payload[SENSOR_OFF_CELL] = (uint8_t)a;
            proto_rx_payload[SENSOR_OFF_PROXIMITY] = (uint8_t)b;
            proto_rx_payload[SENSOR_OFF_FLAGS] = (uint8_t)c;
            le16_put(proto_rx_payload + SENSOR_OFF_ENERGY, (uint16_t)d);
            n = agent_step();
            printf("%d %d %d\n", n, agent_reward, agent_rewarded);
            break;
        case 'Q':
            if (sscanf(line + 1, "%d %d %d", &a, &b, &c) != 3) {
                puts("bad q");
                break;
            }
            q_table[a * N_ACTIONS + b] = (int16_t)c;
            puts("ok");
            break;
        case 'N':
            if (sscanf(line + 1, "%d %d %d", &a, &b, &c) != 3) {
                puts("bad n");
                break;
            }
            visit_base[a * N_ACTIONS + b] = (uint8_t)c;
            puts("ok");
            break;
        case 'B':
            if (sscanf(line + 1, "%d %d", &a, &b) != 2) {
                puts("bad blocked");
                break;
            }
            blocked_base[a] = (uint8_t)b;
            puts("ok");
            break;
        case 'K':
            if (sscanf(line + 1, "%d", &a) != 1) {
                puts("bad clock");
                break;
            }
            explore_clock = (uint16_t)a;
            puts("ok");
            break;
        case 'D':
            printf("%u %u", explore_clock, prng_state);
            for (a = 0; a < agent_cells * N_ACTIONS; a++)
                printf(" %d", q_table[a]);
            for (a = 0; a < agent_cells * N_ACTIONS; a++)
                printf(" %d", visit_base[a]);
            for (a = 0; a < agent_cells; a++)
                printf(" %d", blocked_base[a]);
            putchar('\n');
            break;
        case 'F':
            n = hex_bytes(line + 1, buf, sizeof buf);
            if (n < 0) {
                puts("bad bytes");
                break;
            }
            for (a = 0; a < n; a++) {
                b = proto_feed(buf[a]);
                if (b == PROTO_FRAME) {
                    printf("frame %d %d ", proto_rx_type, proto_rx_seq);
                    print_hex(proto_rx_payload, proto_rx_len);
                    putchar('\n');
                } else if (b == PROTO_ERROR) {
                    printf("error %d %d %d\n", proto_error_reason, proto_rx_type, proto_rx_seq);
                }
            }
            puts("end");
            break;
        case 'T':
            if (proto_truncate() == PROTO_ERROR)
                printf("error %d %d %d\n", proto_error_reason, proto_rx_type, proto_rx_seq);
            else
                puts("none");
            break;
        case 'P': {
            char *rest;
            a = (int)strtol(line + 1, &rest, 10);
            b = (int)strtol(rest, &rest, 10);
            n = hex_bytes(rest, buf + PROTO_HEADER_LEN, PROTO_MAX_PAYLOAD + 1);
            if (n < 0 || n > PROTO_MAX_PAYLOAD) {
                puts("bad payload");
                break;
            }
            n = proto_build(buf, (uint8_t)a, (uint8_t)b, (uint8_t)n);
            print_hex(buf, n);
            putchar('\n');
            break;
        }
        default:
            puts("bad command");
        }
        fflush(stdout);
    }
    return 0;
}
