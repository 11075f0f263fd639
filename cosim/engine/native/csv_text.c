/* signals.csv's rows as text: every value as C's and Python's "%.17g", byte for byte.
 *
 * Seventeen significant digits, correctly rounded (ties to even), are what printf and Python's
 * '%' give; they take a few hundred nanoseconds a value because they work in big-number
 * arithmetic for any double. A run's values lie in a small range (1e-39 < |x| < 1.7e38): there the
 * exact product m * 2^e * 10^s (x = m * 2^e, scaled to 17 digits) fits in 192 bits, so the digits
 * come from two 64 x 128-bit multiplications and a shift, tens of nanoseconds. Outside that range
 * (subnormals, huge values) snprintf formats the value; nan and inf are spelt as Python spells
 * them ("nan" whatever its sign bit, "inf", "-inf"). tests/engine/test_csv_text.py compares against
 * Python's '%.17g' on random bit patterns.
 */

#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <string.h>

typedef unsigned __int128 u128;

enum {
    DIGITS = 17,
    MAX_POW5 = 55,   /* 5^55 < 2^128 */
    VALUE_BYTES = 24 /* the longest value: "-1.2345678901234567e-308" */
};

static const uint64_t D_LOW = 10000000000000000ULL; /* 10^16: the digits are in [10^16, 10^17) */
static const uint64_t D_HIGH = 100000000000000000ULL;

static u128 pow5[MAX_POW5 + 1];
static u128 pow10[39];

__attribute__((constructor)) static void fill_powers(void) {
    pow5[0] = 1;
    for (int k = 1; k <= MAX_POW5; k++) pow5[k] = pow5[k - 1] * 5;
    pow10[0] = 1;
    for (int k = 1; k < 39; k++) pow10[k] = pow10[k - 1] * 10;
}

/* floor(p / 2^r) rounded half to even, p = limbs[0] + limbs[1] 2^64 + limbs[2] 2^128, r > 0;
 * UINT64_MAX when the quotient does not fit (a scale too small for this x). */
static uint64_t shift_round(const uint64_t limbs[3], int r) {
    if (r >= 192) return 0;
    uint64_t q[3] = {0, 0, 0}; /* p >> r */
    int whole = r / 64, bits = r % 64;
    for (int i = 0; i + whole < 3; i++) {
        q[i] = limbs[i + whole] >> bits;
        if (bits && i + whole + 1 < 3) q[i] |= limbs[i + whole + 1] << (64 - bits);
    }
    if (q[1] || q[2]) return UINT64_MAX;
    /* the remainder against half of 2^r: its top bit (r - 1), then any bit below it */
    int top = r - 1;
    int half = (int)((limbs[top / 64] >> (top % 64)) & 1);
    int below = (limbs[top / 64] & ((1ULL << (top % 64)) - 1)) != 0;
    for (int i = 0; i < top / 64 && !below; i++) below = limbs[i] != 0;
    if (half && (below || (q[0] & 1))) q[0]++;
    return q[0];
}

/* round(m * 2^e * 10^s) for the scale s, exactly; UINT64_MAX outside the fast range. */
static uint64_t scaled(uint64_t m, int e, int s) {
    if (s >= 0) {
        if (s > MAX_POW5) return UINT64_MAX;
        /* m 10^s 2^e = (m 5^s) 2^(e + s) */
        u128 p5 = pow5[s];
        u128 low = (u128)m * (uint64_t)p5, high = (u128)m * (uint64_t)(p5 >> 64);
        u128 middle = (low >> 64) + (uint64_t)high;
        uint64_t limbs[3] = {(uint64_t)low, (uint64_t)middle, (uint64_t)((high >> 64) + (middle >> 64))};
        int k = e + s;
        if (k >= 0) {
            if (limbs[1] || limbs[2] || k >= 64 || limbs[0] > (UINT64_MAX >> k)) return UINT64_MAX;
            return limbs[0] << k;
        }
        return shift_round(limbs, -k);
    }
    /* m 2^e / 10^t, t = -s: x >= 1e17, so e > 0 */
    int t = -s;
    if (e < 0 || e > 74 || t > 38) return UINT64_MAX;
    u128 p = (u128)m << e, d = pow10[t];
    u128 q = p / d, rem = p % d;
    if (q >= D_HIGH * 10) return UINT64_MAX;
    if (2 * rem > d || (2 * rem == d && (q & 1))) q++;
    return (uint64_t)q;
}

/* The 17 digits of |x| (nonzero, finite) and its decimal exponent; 0 outside the fast range. */
static int digits_of(double x, uint64_t *digits, int *exponent) {
    uint64_t bits;
    memcpy(&bits, &x, sizeof bits);
    int biased = (int)((bits >> 52) & 0x7ff);
    if (biased == 0) return 0; /* subnormal: snprintf */
    uint64_t m = (bits & ((1ULL << 52) - 1)) | (1ULL << 52);
    int e = biased - 1075;
    int decimal = (int)floor(log10(fabs(x)));
    for (int attempt = 0; attempt < 3; attempt++) { /* log10's floor can be one off near 10^k */
        uint64_t d = scaled(m, e, DIGITS - 1 - decimal);
        if (d == UINT64_MAX) return 0;
        if (d >= D_HIGH) {
            decimal++;
        } else if (d < D_LOW) {
            decimal--;
        } else {
            *digits = d;
            *exponent = decimal;
            return 1;
        }
    }
    return 0;
}

/* Digits without their trailing zeros, "1.25" or "125", from the 17 digits' text. */
static char *mantissa(char *out, const char *text, int before_point, int leading_zeros) {
    int last = DIGITS - 1;
    while (last >= before_point && text[last] == '0') last--;
    if (before_point > 0) {
        memcpy(out, text, (size_t)before_point);
        out += before_point;
    } else {
        *out++ = '0';
    }
    if (last >= before_point) {
        *out++ = '.';
        for (int i = 0; i < leading_zeros; i++) *out++ = '0';
        memcpy(out, text + before_point, (size_t)(last - before_point + 1));
        out += last - before_point + 1;
    }
    return out;
}

/* x as "%.17g" into out (room for 32 bytes), returns the end. */
static char *format_value(char *out, double x) {
    if (isnan(x)) return memcpy(out, "nan", 3), out + 3;
    if (signbit(x)) *out++ = '-';
    if (isinf(x)) return memcpy(out, "inf", 3), out + 3;
    if (x == 0) return *out++ = '0', out;
    uint64_t digits;
    int exponent;
    if (!digits_of(x, &digits, &exponent)) return out + snprintf(out, 32, "%.17g", fabs(x));
    char text[DIGITS + 1];
    for (int i = DIGITS - 1; i >= 0; i--, digits /= 10) text[i] = (char)('0' + digits % 10);
    if (exponent < -4 || exponent >= DIGITS) {
        out = mantissa(out, text, 1, 0);
        return out + sprintf(out, "e%c%02d", exponent < 0 ? '-' : '+', exponent < 0 ? -exponent : exponent);
    }
    if (exponent >= 0) return mantissa(out, text, exponent + 1, 0);
    return mantissa(out, text, 0, -exponent - 1);
}

/* rows x columns values (row-major) as CSV lines into out; returns the bytes written, or -1 when
 * capacity is less than rows * columns * (VALUE_BYTES + 1), what the longest values would take. */
int64_t cosim_csv_rows(const double *values, int64_t rows, int64_t columns, char *out, int64_t capacity) {
    if (capacity < rows * columns * (VALUE_BYTES + 1)) return -1;
    char *p = out;
    for (int64_t r = 0; r < rows; r++) {
        for (int64_t c = 0; c < columns; c++) {
            p = format_value(p, values[r * columns + c]);
            *p++ = c + 1 < columns ? ',' : '\n';
        }
    }
    return p - out;
}
