"""Kernels over event streams: the readers' decoders (bare text, Prophesee EVT 2.0), the text
writer's formatter and the refractory filter."""

from __future__ import annotations

import numba
import numpy as np


@numba.njit(nogil=True, cache=True)
def refractory(pixel, t, period, n_pixels, keep):
    last = np.full(n_pixels, np.iinfo(np.int64).min, np.int64)
    for i in range(len(t)):
        j = pixel[i]
        # Compared as "last <= t - period" so that the initial minimum cannot overflow.
        ok = last[j] <= t[i] - period
        keep[i] = ok
        if ok:
            last[j] = t[i]


@numba.njit(cache=True, nogil=True)
def evt2_count(words):
    n = 0
    for w in words:
        if (w >> 28) <= 1:
            n += 1
    return n


@numba.njit(cache=True, nogil=True)
def evt2_decode(words, x, y, t, p):
    """Decode EVT 2.0 words; returns the number of unknown word types seen."""
    high = np.int64(0)
    last = np.int64(-1)
    wraps = np.int64(0)
    k = 0
    unknown = 0
    for w in words:
        typ = w >> 28
        if typ <= 1:
            x[k] = (w >> 11) & 0x7FF
            y[k] = w & 0x7FF
            t[k] = (((wraps << 28) + high) << 6) | ((w >> 22) & 0x3F)
            p[k] = typ
            k += 1
        elif typ == 8:
            high = np.int64(w & 0x0FFFFFFF)
            if high < last:
                wraps += 1  # the 34-bit µs counter rolled over (every ~4.8 h)
            last = high
        elif typ != 10 and typ != 14 and typ != 15:
            unknown += 1
    return unknown


# The bare-text reader and writer (eventvo.events.formats.text).
ERR_NUMBER, ERR_COLUMNS, ERR_INTEGER, ERR_RANGE, FULL = 1, 2, 3, 4, 5
_POW10 = 10 ** np.arange(10, dtype=np.int64)

#: Byte classes looked up by the parser (one table lookup beats a chain of comparisons).
_DIGIT, _BLANK, _COMMA, _NEWLINE, _OTHER = 0, 1, 2, 3, 4
_CLASS = np.full(256, _OTHER, np.uint8)
_CLASS[ord("0") : ord("9") + 1] = _DIGIT
_CLASS[[ord(" "), ord("\t"), ord("\r")]] = _BLANK
_CLASS[ord(",")] = _COMMA
_CLASS[ord("\n")] = _NEWLINE


@numba.njit(cache=True, nogil=True, inline="always")
def _parse_number(buf, i, n):
    """Parse ``[+-]digits[.digits][e[+-]digits]`` at ``buf[i]``.

    Returns (next index, sign, integer part, fraction in 1e-9 units, ok).
    """
    sign = 1
    if i < n and (buf[i] == 45 or buf[i] == 43):  # - +
        if buf[i] == 45:
            sign = -1
        i += 1
    ip = 0
    ni = 0
    while i < n and _CLASS[buf[i]] == _DIGIT:
        ip = ip * 10 + (buf[i] - 48)  # overflows only past 18 digits, which are rejected below
        ni += 1
        i += 1
    frac = 0
    nf = 0
    nd = ni
    if i < n and buf[i] == 46:  # .
        i += 1
        while i < n and _CLASS[buf[i]] == _DIGIT:
            if nf < 9:
                frac = frac * 10 + (buf[i] - 48)
                nf += 1
            nd += 1
            i += 1
        frac *= _POW10[9 - nf]
    if nd == 0 or ni > 18:
        return i, sign, ip, frac, False
    if i < n and (buf[i] == 101 or buf[i] == 69):  # e E
        i += 1
        esign = 1
        if i < n and (buf[i] == 45 or buf[i] == 43):
            if buf[i] == 45:
                esign = -1
            i += 1
        ne = 0
        e = 0
        while i < n and _CLASS[buf[i]] == _DIGIT:
            e = e * 10 + (buf[i] - 48)
            ne += 1
            i += 1
        if ne == 0 or e > 18:
            return i, sign, ip, frac, False
        v = (ip + frac * 1e-9) * 10.0 ** (esign * e)
        ip = int(np.floor(v))
        frac = int(np.rint((v - ip) * 1e9))
        if frac >= 1_000_000_000:
            ip += 1
            frac -= 1_000_000_000
    return i, sign, ip, frac, True


@numba.njit(cache=True, nogil=True, inline="always")
def _to_us(sign, ip, frac, mode):
    """Time value in unit ``mode`` (0 s, 1 ms, 2 µs, 3 ns) → µs, rounded to the nearest µs."""
    if mode == 0:
        v = ip * 1_000_000 + (frac + 500) // 1000
    elif mode == 1:
        v = ip * 1000 + (frac + 500_000) // 1_000_000
    elif mode == 2:
        v = ip + (frac + 500_000_000) // 1_000_000_000
    else:
        v = (ip + 500) // 1000
    return sign * v


@numba.njit(cache=True, nogil=True)
def parse_text_block(buf, n, roles, mode, x, y, t, p, row):
    """Parse event lines of ``buf[:n]`` into ``x, y, t, p`` from index ``row`` on.

    ``roles[j]`` says what column j is: 0 t, 1 x, 2 y, 3 p, -1 ignored. Blank lines and lines
    starting with ``#`` are skipped; fields are separated by spaces, tabs or commas.

    Returns (rows written up to, error code, byte offset of the bad line, fields on that line);
    code ``FULL`` means the columns are full and parsing stopped before the line at that offset.
    """
    ncols = len(roles)
    cap = len(t)
    i = 0
    while i < n:
        k = _CLASS[buf[i]]
        if k == _BLANK or k == _NEWLINE:
            i += 1
            continue
        if buf[i] == 35:  # '#' comment line
            while i < n and buf[i] != 10:
                i += 1
            continue
        if row == cap:
            return row, FULL, i, 0
        line = i
        field = 0
        while True:
            i, sign, ip, frac, ok = _parse_number(buf, i, n)
            if not ok or (i < n and (_CLASS[buf[i]] == _DIGIT or _CLASS[buf[i]] == _OTHER)):
                return row, ERR_NUMBER, line, field
            role = roles[field] if field < ncols else -1
            if role == 0:
                t[row] = _to_us(sign, ip, frac, mode)
            elif role == 1 or role == 2:
                if frac != 0:
                    return row, ERR_INTEGER, line, field
                if sign < 0 or ip > 65535:
                    return row, ERR_RANGE, line, field
                if role == 1:
                    x[row] = ip
                else:
                    y[row] = ip
            elif role == 3:
                if frac != 0:
                    return row, ERR_INTEGER, line, field
                p[row] = 1 if sign * ip > 0 else -1
            field += 1
            while i < n and _CLASS[buf[i]] == _BLANK:
                i += 1
            if i < n and buf[i] == 44:  # one comma, with blanks around it
                i += 1
                while i < n and _CLASS[buf[i]] == _BLANK:
                    i += 1
            if i >= n or buf[i] == 10:
                break
        if field != ncols:
            return row, ERR_COLUMNS, line, field
        row += 1
    return row, 0, 0, 0


@numba.njit(cache=True, nogil=True)
def _put_uint(out, j, v):
    """Write the decimal digits of ``v >= 0`` at ``out[j]``; returns the next index."""
    if v == 0:
        out[j] = 48
        return j + 1
    k = 0
    tmp = v
    while tmp > 0:
        tmp //= 10
        k += 1
    for m in range(k - 1, -1, -1):
        out[j + m] = 48 + v % 10
        v //= 10
    return j + k


@numba.njit(cache=True, nogil=True)
def format_text_block(x, y, t, p, seconds, out):
    """Format events as ``t x y p`` lines (p as 0/1) into ``out``; returns the bytes used."""
    j = 0
    for i in range(len(t)):
        v = t[i]
        if v < 0:
            out[j] = 45
            j += 1
            v = -v
        if seconds:
            j = _put_uint(out, j, v // 1_000_000)
            out[j] = 46
            frac = v % 1_000_000
            for m in range(6, 0, -1):
                out[j + m] = 48 + frac % 10
                frac //= 10
            j += 7
        else:
            j = _put_uint(out, j, v)
        out[j] = 32
        j = _put_uint(out, j + 1, np.int64(x[i]))
        out[j] = 32
        j = _put_uint(out, j + 1, np.int64(y[i]))
        out[j] = 32
        out[j + 1] = 49 if p[i] > 0 else 48
        out[j + 2] = 10
        j += 3
    return j
