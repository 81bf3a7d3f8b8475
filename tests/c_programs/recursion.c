/* Recursive Fibonacci and Ackermann (small), a recursive quicksort on idata; stack depth matters. */
#include <stdint.h>
__xdata uint16_t fib_out[12];
__xdata uint16_t ack_out[4];
__idata uint8_t q[24];
static uint16_t fib(uint8_t n) { return n < 2 ? n : fib(n - 1) + fib(n - 2); }
static uint16_t ack(uint8_t m, uint16_t n)
{
    if (m == 0) return n + 1;
    if (n == 0) return ack(m - 1, 1);
    return ack(m - 1, ack(m, n - 1));
}
static void qsort8(uint8_t lo, uint8_t hi)
{
    uint8_t i = lo, j = hi, p = q[(lo + hi) / 2], t;
    while (i <= j) {
        while (q[i] < p) i++;
        while (q[j] > p) j--;
        if (i <= j) { t = q[i]; q[i] = q[j]; q[j] = t; i++; if (j == 0) break; j--; }
    }
    if (lo < j) qsort8(lo, j);
    if (i < hi) qsort8(i, hi);
}
void main(void)
{
    uint8_t i;
    for (i = 0; i < 12; i++) fib_out[i] = fib(i);
    for (i = 0; i < 4; i++) ack_out[i] = ack(1, i);
    for (i = 0; i < 24; i++) q[i] = (uint8_t)(i * 37 + 11);
    qsort8(0, 23);
    while (1) ;
}
