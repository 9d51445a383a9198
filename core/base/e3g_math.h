/* e3g_math.h — the small numeric helpers several stages share, inline and exact: splitmix64 (the
 * project's seed mixer and simple random stream) and the smoothstep ramp. No state, no
 * allocation; random generators that keep state (xoshiro in dataset/, tests' t_rng) build on
 * splitmix64 but live with their users. */
#ifndef E3G_MATH_H
#define E3G_MATH_H

#include <stdint.h>

/* splitmix64 (Steele, Lea, Flood 2014): advances *state by the golden-ratio increment and returns
 * a well-mixed 64-bit value; the same on every platform. */
static inline uint64_t e3g_splitmix64(uint64_t *state)
{
    uint64_t z = (*state += 0x9E3779B97F4A7C15ull);
    z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
    z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
    return z ^ (z >> 31);
}

/* A uniform double in [0, 1) from the top 53 bits of the next splitmix64 value. */
static inline double e3g_splitmix_unit(uint64_t *state)
{
    return (double)(e3g_splitmix64(state) >> 11) * 0x1.0p-53;
}

/* Smooth step from 0 (x <= a) to 1 (x >= b), 3t^2 - 2t^3 between; a > b gives the falling step. */
static inline double e3g_smoothstep(double a, double b, double x)
{
    double t = (x - a) / (b - a);
    t = t < 0.0 ? 0.0 : t > 1.0 ? 1.0 : t;
    return t * t * (3.0 - 2.0 * t);
}

#endif
