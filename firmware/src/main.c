/* The executive (paper, section 6): a 1 ms timer-0 tick schedules the tasks, the CPU idles in between.
 *   every loop  : host commands (UART rings -> frame parser -> dispatch), the pending SENSOR ACK
 *   every tick  : inter-byte timeout of a frame in progress
 *   every STEP_PERIOD_MS ticks : one half-step per motor while a move runs
 * The learning step itself (state, selection, update) runs inside the SENSOR command. */
#include "board.h"
#include "agent.h"
#include "commands.h"
#include "eeprom.h"
#include "eeprom_layout.h"
#include "explore.h"
#include "motors.h"
#include "protocol.h"
#include "proto.h"
#include "stats.h"
#include "tick.h"
#include "uart.h"

/* Reset cause. A marker in internal RAM survives the RST pin but not a power cut (power-on contents are
 * random: a 4-byte pattern plus its complement matches by chance once in 2^64). SDCC's startup code clears
 * internal RAM after _sdcc_external_startup(), so the verdict is parked in an external-RAM mailbox outside
 * the linker's XSEG (which is cleared too) and collected by main(). */
#define MARKER_LEN 4
#define RESET_MAILBOX_ADDR (XRAM_SIZE - 1)      /* the linker's XSEG ends below it (Makefile) */
static CODE const uint8_t marker_pattern[MARKER_LEN] = {0x5A, 0xC3, 0x96, 0x3C};
static __idata uint8_t reset_marker[2 * MARKER_LEN];
static __xdata __at(RESET_MAILBOX_ADDR) volatile uint8_t reset_mailbox;
IDATA uint8_t reset_cause;

volatile DATA uint16_t tick_ms; /* direct: the tick interrupt increments it without touching R0 or PSW */

unsigned char _sdcc_external_startup(void)
{
    uint8_t i;
    reset_mailbox = RESET_PIN;
    for (i = 0; i < MARKER_LEN; i++)
        if (reset_marker[i] != marker_pattern[i] || (uint8_t)(reset_marker[i] ^ reset_marker[i + MARKER_LEN]) != 0xFF)
            reset_mailbox = RESET_POWER_ON;
    return 0; /* 0: let the startup code initialise the variables */
}

static void arm_marker(void)
{
    uint8_t i;
    for (i = 0; i < MARKER_LEN; i++)
        reset_marker[i + MARKER_LEN] = ~(reset_marker[i] = marker_pattern[i]);
}

#if 0x10000UL - (MACHINE_CYCLES_PER_SECOND + TICKS_PER_SECOND / 2) / TICKS_PER_SECOND + TICK_STOPPED_CYCLES != \
    TICK_RELOAD_HIGH * 256UL + TICK_RELOAD_LOW
#error "TICK_RELOAD_HIGH:LOW must equal TICK_RELOAD"
#endif
#ifdef __SDCC
/* In assembly: it hits the learning step up to three times (SDCC's version saved ACC, R0, R6, R7 and PSW:
 * 45 cycles each time; this one takes 25 with its vector's LJMP, 14 when it wrote the reload). The reload
 * is added, not written: timer 0 holds the cycles since its overflow (the interrupt's latency, longer when
 * the serial interrupt ran first), and TL0:TH0 += TICK_RELOAD with the timer stopped for exactly
 * TICK_STOPPED_CYCLES puts the next overflow TICK_CYCLES after this one. PSW is saved for the ADD's
 * flags; INC and MOV leave the rest alone. */
void tick_isr(void) __interrupt(TF0_VECTOR) __naked
{
    __asm
        push acc
        push psw
        clr  _TR0                ; stopped from here ...
        mov  a, _TL0             ; 1 cycle each up to the SETB: TICK_STOPPED_CYCLES
        add  a, #TICK_RELOAD_LOW
        mov  _TL0, a
        mov  a, _TH0
        addc a, #TICK_RELOAD_HIGH
        mov  _TH0, a
        setb _TR0                ; ... to here
        inc  _tick_ms            ; tick_ms++
        mov  a, _tick_ms
        jnz  00001$
        inc  (_tick_ms + 1)
    00001$:
        pop  psw
        pop  acc
        reti
    __endasm;
}
#else
void tick_isr(void) __interrupt(TF0_VECTOR)
{
    uint16_t counted;
    TR0 = 0;
    counted = ((uint16_t)TH0 << 8 | TL0) + TICK_RELOAD; /* SDCC's code stands still longer than the assembly's */
    TL0 = (uint8_t)counted;
    TH0 = (uint8_t)(counted >> 8);
    TR0 = 1;
    tick_ms++;
}
#endif

uint16_t tick_now(void)
{
    uint16_t t;
    ET0 = 0;
    t = tick_ms;
    ET0 = 1;
    return t;
}

void tick_init(void)
{
    TMOD = (TMOD & 0xF0) | TMOD_T0_MODE1;
    TL0 = (uint8_t)TICK_FIRST;
    TH0 = (uint8_t)(TICK_FIRST >> 8);
    ET0 = 1;
    TR0 = 1;
}

static void cycle_counter_init(void)
{
    RCAP2L = 0;
    RCAP2H = 0;
    TL2 = 0;
    TH2 = 0;
    T2CON = T2CON_AUTORELOAD_TIMER;
    TR2 = 1;
}

/* The EEPROM header (magic, layout version, reserved 0xFF): ee_write() compares before writing, so a
 * good header costs one page read and a blank or foreign one is rewritten. */
static XDATA uint8_t ee_header[EE_PAGE_SIZE];
static CODE const char magic[EE_MAGIC_LEN + 1] = EE_MAGIC;

static void check_eeprom_header(void)
{
    uint8_t i;
    for (i = 0; i < EE_PAGE_SIZE; i++)
        ee_header[i] = i < EE_MAGIC_LEN ? (uint8_t)magic[i] : EE_HEADER_FILL;
    ee_header[EE_MAGIC_LEN] = EE_LAYOUT_VERSION;
    (void)ee_write(EE_HEADER_ADDR, ee_header, EE_PAGE_SIZE); /* no EEPROM: its commands NAK later */
}

/* frames: bytes from the RX ring, stamped on arrival; a gap longer than the inter-byte timeout inside a
 * frame drops it with NAK TRUNCATED */
static IDATA uint8_t last_byte_tick;

/* a frame in progress whose next byte came (or has not come) after more than the inter-byte timeout */
static void check_gap(uint8_t now)
{
    if (proto_in_frame() && (uint8_t)(now - last_byte_tick) > PROTO_INTERBYTE_TIMEOUT_MS) {
        proto_truncate();
        commands_reject();
    }
}

static void host_task(void)
{
    uint8_t b, result;
    while (uart_rx_available() && !commands_waiting()) {
        b = uart_rx_pop();
        check_gap(uart_rx_stamp);
        last_byte_tick = uart_rx_stamp;
        result = proto_feed(b);
        if (result == PROTO_FRAME)
            commands_dispatch();
        else if (result == PROTO_ERROR)
            commands_reject();
    }
}


void main(void)
{
    uint16_t now, last_tick, last_step_tick;

    reset_cause = reset_mailbox;
    arm_marker();

    P1 = COILS_OFF;
    i2c_release();
    motors_init();
    explore_init();
    tick_init();
    cycle_counter_init();
    uart_init();
    EA = 1;

    check_eeprom_header();
    stats_load();
    commands_boot(reset_cause);

    last_tick = last_step_tick = tick_now();
    for (;;) {
        host_task();
        commands_poll();
        now = tick_now();
        if (now != last_tick) {
            last_tick = now;
            if (!uart_rx_available())
                check_gap((uint8_t)now);
            if ((uint16_t)(now - last_step_tick) >= STEP_PERIOD_MS) {
                last_step_tick = now;
                motors_period();
            }
            continue; /* look again before sleeping: the tick may have made work */
        }
        if (!uart_rx_available() || commands_waiting())
            PCON |= IDL; /* any interrupt (tick, UART) wakes the CPU */
    }
}
