/* Insertion sort and bubble sort of pseudo-random xdata arrays; results stay in xdata. */
#include <stdint.h>
#define N 64
__xdata uint16_t a[N];
__xdata uint8_t b[N];
static uint16_t seed = 12345;
static uint16_t rnd(void) { seed = seed * 25173u + 13849u; return seed; }
void main(void)
{
    uint8_t i, j, round;
    for (round = 0; round < 4; round++) {
        for (i = 0; i < N; i++) { a[i] = rnd(); b[i] = (uint8_t)(rnd() >> 5); }
        for (i = 1; i < N; i++) {
            uint16_t key = a[i];
            j = i;
            while (j > 0 && a[j - 1] > key) { a[j] = a[j - 1]; j--; }
            a[j] = key;
        }
        for (i = 0; i < N - 1; i++)
            for (j = 0; j < N - 1 - i; j++)
                if (b[j] > b[j + 1]) { uint8_t t = b[j]; b[j] = b[j + 1]; b[j + 1] = t; }
    }
    while (1) ;
}
