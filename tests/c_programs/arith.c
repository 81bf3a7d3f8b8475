/* Signed/unsigned 8/16/32-bit multiply, divide, modulo, shifts; results in xdata. */
#include <stdint.h>
__xdata int32_t r32[32];
__xdata uint16_t r16[32];
__xdata int8_t r8[16];
void main(void)
{
    int32_t x = 123456789l, y = -98765l;
    uint16_t u = 54321u, v = 123u;
    int8_t s = -77, t = 9;
    uint8_t i;
    for (i = 0; i < 8; i++) {
        r32[4 * i + 0] = x * y;
        r32[4 * i + 1] = x / (y + i);
        r32[4 * i + 2] = x % (y - 3 * i);
        r32[4 * i + 3] = (x >> i) ^ (y << i);
        r16[4 * i + 0] = u * v;
        r16[4 * i + 1] = u / (v + i);
        r16[4 * i + 2] = u % (v + 7 * i);
        r16[4 * i + 3] = (uint16_t)((int16_t)u >> i);
        r8[2 * i] = s * t;
        r8[2 * i + 1] = s / (t + (int8_t)i);
        x = x * 3 + 7;
        y = y - x / 1000;
        u = u * 5 + v;
        v = v + 17;
        s = s + 13;
        t = t - 1;
        if (t == 0) t = 5;
    }
    while (1) ;
}
