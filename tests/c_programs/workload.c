/* Benchmark workload that never ends: sorting, CRC, long arithmetic and a timer-0 interrupt,
   repeated forever (bench/emulator_speed.py runs it for 100 M+ instructions). */
#include <stdint.h>
#include <8052.h>
#define N 48
__xdata uint16_t a[N];
__xdata uint8_t buf[128];
__xdata uint32_t results[8];
volatile uint16_t ticks;
static uint16_t seed = 1;
void t0_isr(void) __interrupt(1) { ticks++; }
static uint16_t rnd(void) { seed = seed * 25173u + 13849u; return seed; }
static void sort(void)
{
    uint8_t i, j;
    for (i = 0; i < N; i++) a[i] = rnd();
    for (i = 1; i < N; i++) {
        uint16_t key = a[i];
        j = i;
        while (j > 0 && a[j - 1] > key) { a[j] = a[j - 1]; j--; }
        a[j] = key;
    }
}
static uint16_t crc16(void)
{
    uint16_t crc = 0xFFFF;
    uint8_t i, k;
    for (i = 0; i < 128; i++) {
        buf[i] = (uint8_t)rnd();
        crc ^= (uint16_t)buf[i] << 8;
        for (k = 0; k < 8; k++) crc = (crc & 0x8000) ? (crc << 1) ^ 0x1021 : crc << 1;
    }
    return crc;
}
void main(void)
{
    uint32_t x = 1;
    uint8_t round = 0;
    TMOD = 0x02; TH0 = 0x00; TL0 = 0x00;   /* timer 0 mode 2: an interrupt every 256 cycles */
    ET0 = 1; EA = 1; TR0 = 1;
    while (1) {
        sort();
        results[round & 7] = crc16();
        x = x * 1103515245ul + 12345ul;
        results[(round + 1) & 7] ^= x / (uint32_t)(ticks | 1);
        round++;
    }
}
