#!/usr/bin/env python3
"""Makes scenes/models/sky.exr, the bundled environment map: a procedural
clear sky with a small, very bright sun and a soft horizon, written by this
script so that its licence is the project's.

    pip install numpy OpenEXR
    python3 tests/data/envmap/make_sky.py            # writes scenes/models/sky.exr
    python3 tests/data/envmap/make_sky.py --width 256 --out /tmp/sky256.exr

Layout: equirectangular, radiant's (and Mitsuba 3's) convention: texel
(i, j) of a W x H image covers u in [i/W, (i+1)/W), v in [j/H, (j+1)/H), the
direction of (u, v) is d = (sin t sin p, cos t, -sin t cos p) with p = 2 pi u
and t = pi v, +Y up: the top row looks straight up, the left edge along -Z,
u = 1/4 along +X.

Each texel holds the mean radiance over its area (the sun's disc, whose edge
cuts texels, is supersampled), in linear RGB, as half floats (the sun's
radiance, about 1.2e4, is below the half-float limit of 65504).

- sky: a blue zenith brightening to a pale horizon, with a glow around the
  sun;
- sun: a disc of angular radius SUN_RADIUS_DEG at SUN_ELEVATION_DEG, with
  limb darkening, whose irradiance on a surface facing it is SUN_IRRADIANCE;
- ground: a dim brown-grey below the horizon, blended into the sky over a
  few degrees (the soft horizon).

It prints the sun's direction, solid angle and irradiance, and the sky's
irradiance on a horizontal plane, computed from the texels written.
"""

import argparse
import math
import os

import numpy as np
import OpenEXR

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.abspath(os.path.join(HERE, "..", "..", ".."))

SUN_ELEVATION_DEG = 32.0
# The direction of the sun's foot on the horizon, (x, z): to the left of and
# behind the bundled showcase's camera (which looks along -Z), so that the
# shadows fall back and to the right, in view.
SUN_HORIZONTAL = (-0.75, 0.45)
SUN_RADIUS_DEG = 0.75
SUN_IRRADIANCE = 5.0
SUN_COLOUR = np.array([1.0, 0.93, 0.84])
ZENITH = np.array([0.08, 0.16, 0.40])
HORIZON = np.array([0.42, 0.46, 0.52])
GROUND = np.array([0.08, 0.07, 0.06])
HORIZON_SOFTNESS_DEG = 3.0


def directions(u, v):
    p, t = 2 * np.pi * u, np.pi * v
    return np.stack([np.sin(t) * np.sin(p), np.cos(t), -np.sin(t) * np.cos(p)], axis=-1)


def sun_direction():
    e = math.radians(SUN_ELEVATION_DEG)
    hx, hz = SUN_HORIZONTAL
    n = math.hypot(hx, hz)
    return np.array([math.cos(e) * hx / n, math.sin(e), math.cos(e) * hz / n])


def sun_radiance():
    """Radiance at the disc's centre such that the limb-darkened disc gives
    SUN_IRRADIANCE at normal incidence: E = L0 * 2 pi int (1 - 0.6 (1 - mu'))
    ... over the disc, done numerically."""
    r = math.radians(SUN_RADIUS_DEG)
    a = np.linspace(0, r, 20001)
    mid = 0.5 * (a[1:] + a[:-1])
    # Limb darkening by the position on the disc: mu = sqrt(1 - (a/r)^2).
    mu = np.sqrt(np.maximum(0.0, 1 - (mid / r) ** 2))
    shape = 1 - 0.6 * (1 - mu)
    e = np.sum(shape * np.cos(mid) * np.sin(mid) * np.diff(a)) * 2 * np.pi
    return SUN_IRRADIANCE / e


def sky(d, s):
    """Sky and ground radiance (no sun disc) for unit directions d."""
    y = d[..., 1]
    elev = np.arcsin(np.clip(y, -1, 1))
    t = np.exp(-np.maximum(elev, 0) / 0.22)[..., None]
    above = ZENITH * (1 - t) + HORIZON * t
    cos_sun = np.clip(d @ s, -1, 1)
    glow = 0.45 * np.exp(-np.arccos(cos_sun) / 0.12) + 0.12 * np.exp(-np.arccos(cos_sun) / 0.6)
    above = above + glow[..., None] * SUN_COLOUR
    w = 0.5 * (1 + np.tanh(elev / math.radians(HORIZON_SOFTNESS_DEG)))[..., None]
    return above * w + GROUND * (1 - w)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--width", type=int, default=1024)
    ap.add_argument("--out", default=os.path.join(ROOT, "scenes", "models", "sky.exr"))
    args = ap.parse_args()
    w, h = args.width, args.width // 2
    s = sun_direction()
    l0 = sun_radiance()
    r = math.radians(SUN_RADIUS_DEG)

    # Sky: its mean over each texel by 4 x 4 subsamples (it is smooth).
    sub = 4
    img = np.zeros((h, w, 3))
    for a in range(sub):
        for b in range(sub):
            u = (np.arange(w)[None, :] + (b + 0.5) / sub) / w
            v = (np.arange(h)[:, None] + (a + 0.5) / sub) / h
            img += sky(directions(u + 0 * v, v + 0 * u), s)
    img /= sub * sub

    # Sun: the texels near it, 32 x 32 subsamples each, area-weighted
    # (the solid angle of a subsample is proportional to sin t).
    uu, vv = np.meshgrid((np.arange(w) + 0.5) / w, (np.arange(h) + 0.5) / h)
    near = directions(uu, vv) @ s > math.cos(r + 4 * math.pi / h)
    ss = 32
    for j, i in zip(*np.nonzero(near)):
        off = (np.arange(ss) + 0.5) / ss
        u = (i + off[None, :]) / w
        v = (j + off[:, None]) / h
        d = directions(u + 0 * v, v + 0 * u)
        ang = np.arccos(np.clip(d @ s, -1, 1))
        mu = np.sqrt(np.maximum(0.0, 1 - (ang / r) ** 2))
        disc = np.where(ang < r, l0 * (1 - 0.6 * (1 - mu)), 0.0)
        weight = np.sin(np.pi * v + 0 * u)
        img[j, i] += SUN_COLOUR * np.sum(disc * weight) / np.sum(weight)

    half = img.astype(np.float16)
    assert np.all(np.isfinite(half)), "a texel overflows half floats"
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    with OpenEXR.File(header, {"RGB": half}) as f:
        f.write(args.out)

    # What was written, measured from the texels.
    out = half.astype(np.float64)
    t0 = np.pi * np.arange(h) / h
    t1 = np.pi * (np.arange(h) + 1) / h
    omega = ((np.cos(t0) - np.cos(t1)) * 2 * np.pi / w)[:, None]
    d = directions(uu, vv)
    lum = out @ np.array([0.2126, 0.7152, 0.0722])
    sun_px = near & (lum > 1000)
    e_sun = np.sum((lum * omega * np.maximum(d @ s, 0))[sun_px])
    e_sky = np.sum((lum * omega * np.maximum(d[..., 1], 0))[~sun_px])
    print(f"{args.out}: {w}x{h}, {os.path.getsize(args.out)} bytes")
    print(f"sun: direction {np.round(s, 4).tolist()}, u = {np.arctan2(s[0], -s[2]) / (2 * np.pi) % 1:.4f}, "
          f"v = {np.arccos(s[1]) / np.pi:.4f}, radiance {l0:.0f}, solid angle {np.pi * r * r:.3e} sr, "
          f"{int(sun_px.sum())} texels")
    print(f"luminance irradiance: sun {e_sun:.2f} facing it, sun on a horizontal plane "
          f"{e_sun * s[1]:.2f}, sky on a horizontal plane {e_sky:.2f}")
    print(f"mean radiance {(out * omega[..., None]).sum(axis=(0, 1)) / (4 * np.pi)}")


if __name__ == "__main__":
    main()
