"""Warp kernels of the simulator's camera; wrapped by :mod:`exanav.kernels.render`.

One thread renders one pixel (``dim=(H, W)``, ``i, j = wp.tid()`` as row, col): its
world ray is tested against the vertical rectangles binned to its screen tile, the
ground plane ``z = 0`` and an optional ceiling plane; the nearest hit is shaded by
bilinear texture sampling, fogged, and passed through the illumination model.
"""

# Warp needs typed constructors (int(0), float(0.0)) for variables mutated inside
# dynamic loops or branches: a bare literal is a constant to Warp.
# ruff: noqa: UP018, RUF046

import warp as wp

wp.set_module_options({"enable_backward": False})

BIG = wp.constant(1.0e30)
NEAR = wp.constant(1.0e-3)  # [m] nearest hit accepted

# rectangle record layout (one row of ``rects``), shared with kernels/render.py
R_PX = wp.constant(0)  # bottom-left corner x, y, z [m]
R_UX = wp.constant(3)  # horizontal unit direction ux, uy
R_W = wp.constant(5)  # width [m]
R_H = wp.constant(6)  # height [m]
R_TEX = wp.constant(7)  # atlas col0, row0, width, height [texels]
R_REP = wp.constant(11)  # texture repeats along u, v
R_TINT = wp.constant(13)  # RGB multiplier
R_FIELDS = wp.constant(16)
LUMA_STRIDE = wp.constant(4)  # auto exposure meters every 4th pixel of every 4th row


@wp.func
def wrap_pair(f: float, n: int) -> wp.vec2i:
    """Texel indices (floor(f) mod n, floor(f) + 1 mod n), both in [0, n)."""
    nf = float(n)
    u = f - nf * wp.floor(f / nf)  # in [0, n), one float division instead of two int mods
    # clamped both ways: float32 rounding can put u just below 0 for large |f|
    a = wp.clamp(int(u), 0, n - 1)
    b = a + 1
    if b >= n:
        b = 0
    return wp.vec2i(a, b)


@wp.func
def diamond_angle(x: float, y: float) -> float:
    """Return a monotone stand-in for atan2(y, x) in [0, 4) (quarter turns, no trig)."""
    ax = wp.abs(x)
    ay = wp.abs(y)
    s = ax + ay
    if s <= 0.0:
        return 0.0
    if y >= 0.0:
        if x >= 0.0:
            return y / s
        return 1.0 - x / s
    if x < 0.0:
        return 2.0 - y / s
    return 3.0 + x / s


@wp.func
def fast_log2(x: float, top: int) -> float:
    """Piecewise-linear log2 of ``x`` clamped to [0, top] (error < 0.09; mip selection)."""
    if x <= 1.0:
        return 0.0
    k = int(0)
    p = float(1.0)
    while k < top and p * 2.0 <= x:
        p = p * 2.0
        k += 1
    if k >= top:
        return float(top)
    return float(k) + (x / p - 1.0)


@wp.func
def sample_alpha(atlas: wp.array3d[wp.uint8], region: wp.vec4, tu: float, tv: float) -> float:
    """Bilinear alpha of an atlas region, repeating; (tu, tv) in texels (col, row)."""
    fx = tu - 0.5
    fy = tv - 0.5
    x0f = wp.floor(fx)
    y0f = wp.floor(fy)
    ax = fx - x0f
    ay = fy - y0f
    xw = wrap_pair(x0f, int(region[2]))
    yw = wrap_pair(y0f, int(region[3]))
    c0 = int(region[0])
    r0 = int(region[1])
    v00 = float(atlas[yw[0] + r0, xw[0] + c0, 3])
    v01 = float(atlas[yw[0] + r0, xw[1] + c0, 3])
    v10 = float(atlas[yw[1] + r0, xw[0] + c0, 3])
    v11 = float(atlas[yw[1] + r0, xw[1] + c0, 3])
    top = v00 + ax * (v01 - v00)
    bot = v10 + ax * (v11 - v10)
    return top + ay * (bot - top)


@wp.func
def sample_atlas_rgb(
    atlas: wp.array3d[wp.uint8], region: wp.vec4, tu: float, tv: float
) -> wp.vec3:
    """As :func:`sample_atlas` for the colour channels only."""
    w = int(region[2])
    h = int(region[3])
    fx = tu - 0.5
    fy = tv - 0.5
    x0f = wp.floor(fx)
    y0f = wp.floor(fy)
    ax = fx - x0f
    ay = fy - y0f
    xw = wrap_pair(x0f, w)
    yw = wrap_pair(y0f, h)
    xa = xw[0] + int(region[0])
    xb = xw[1] + int(region[0])
    ya = yw[0] + int(region[1])
    yb = yw[1] + int(region[1])
    out = wp.vec3(0.0)
    for c in range(3):
        v00 = float(atlas[ya, xa, c])
        v01 = float(atlas[ya, xb, c])
        v10 = float(atlas[yb, xa, c])
        v11 = float(atlas[yb, xb, c])
        top = v00 + ax * (v01 - v00)
        bot = v10 + ax * (v11 - v10)
        out[c] = top + ay * (bot - top)
    return out


@wp.func
def sample_level(
    ground: wp.array[wp.uint8], levels: wp.array2d[wp.int32], lvl: int, u0: float, v0: float
) -> wp.vec3:
    """Bilinear RGB sample of mip level ``lvl``; (u0, v0) in level-0 texels, clamped."""
    off = levels[lvl, 0]
    w = levels[lvl, 1]
    h = levels[lvl, 2]
    scale = 1.0 / float(int(1) << lvl)
    fx = u0 * scale - 0.5
    fy = v0 * scale - 0.5
    x0f = wp.floor(fx)
    y0f = wp.floor(fy)
    ax = fx - x0f
    ay = fy - y0f
    xa = wp.clamp(int(x0f), 0, w - 1)
    xb = wp.clamp(int(x0f) + 1, 0, w - 1)
    ya = wp.clamp(int(y0f), 0, h - 1)
    yb = wp.clamp(int(y0f) + 1, 0, h - 1)
    i00 = off + (ya * w + xa) * 3
    i01 = off + (ya * w + xb) * 3
    i10 = off + (yb * w + xa) * 3
    i11 = off + (yb * w + xb) * 3
    out = wp.vec3(0.0)
    for c in range(3):
        v00 = float(ground[i00 + c])
        v01 = float(ground[i01 + c])
        v10 = float(ground[i10 + c])
        v11 = float(ground[i11 + c])
        top = v00 + ax * (v01 - v00)
        bot = v10 + ax * (v11 - v10)
        out[c] = top + ay * (bot - top)
    return out


@wp.func
def illuminate(
    col: wp.vec3, tone: wp.array2d[float], noise: float, seed: int, pixel: int
) -> wp.vec3:
    """Apply the tone curve (a 256-entry table per channel) and Gaussian sensor noise."""
    out = wp.vec3(0.0)
    for c in range(3):
        k = wp.clamp(int(col[c] + 0.5), 0, 255)
        out[c] = tone[c, k]
    if noise > 0.0:
        state = wp.rand_init(seed, pixel)
        for c in range(3):
            out[c] = wp.clamp(out[c] + noise * wp.randn(state), 0.0, 255.0)
    return out


@wp.kernel
def render_frame(
    rays: wp.array2d[wp.vec3],
    rot: wp.mat33,
    origin: wp.vec3,
    pixel_angle: float,
    ground: wp.array[wp.uint8],
    levels: wp.array2d[wp.int32],
    n_levels: int,
    map_origin: wp.vec2,
    map_res: float,
    info: wp.array3d[wp.uint8],
    materials: wp.array2d[float],
    atlas: wp.array3d[wp.uint8],
    rects: wp.array2d[float],
    rect_dmin: wp.array[float],
    tile_size: int,
    tile_count: wp.array2d[wp.int32],
    tile_items: wp.array3d[wp.int32],
    sky_region: wp.vec4,
    ceiling_z: float,
    ceiling_region: wp.vec4,
    ceiling_texel_m: float,
    ceiling_mean: wp.vec3,
    haze: wp.vec3,
    fog_m: float,
    out_lin: wp.array3d[float],
    out_mask: wp.array2d[wp.uint8],
    luma_sum: wp.array[float],
):
    """Render one frame's scene radiance (before exposure) and its traversable mask.

    ``rays`` are unit camera-frame directions (x right, y down, z forward) per pixel,
    ``rot`` maps them to the world (z up) and ``origin`` is the optical centre [m].
    The mask is 1 where the visible surface is ground whose traversable weight >= 0.5.
    """
    i, j = wp.tid()
    d = rot * rays[i, j]
    best_t = float(BIG)
    hit = int(0)  # 0 sky, 1 ground, 2 rectangle, 3 ceiling
    col = wp.vec3(0.0)
    # the ground (or ceiling) bounds the search: rectangles farther away are hidden
    if d[2] < -1.0e-6:
        best_t = -origin[2] / d[2]
        hit = int(1)
    elif ceiling_z > 0.0 and d[2] > 1.0e-6:
        best_t = (ceiling_z - origin[2]) / d[2]
        hit = int(3)

    ti = i / tile_size
    tj = j / tile_size
    n = tile_count[ti, tj]
    for k in range(n):
        r = tile_items[ti, tj, k]
        if rect_dmin[r] >= best_t:
            break  # items are sorted by distance: nothing farther can be nearer
        ux = rects[r, R_UX]
        uy = rects[r, R_UX + 1]
        denom = -d[0] * uy + d[1] * ux  # dot(d, n) with n = (-uy, ux, 0)
        if wp.abs(denom) < 1.0e-9:
            continue
        px = rects[r, R_PX] - origin[0]
        py = rects[r, R_PX + 1] - origin[1]
        t = (-px * uy + py * ux) / denom
        if t <= NEAR or t >= best_t:
            continue
        qx = origin[0] + t * d[0] - rects[r, R_PX]
        qy = origin[1] + t * d[1] - rects[r, R_PX + 1]
        qz = origin[2] + t * d[2] - rects[r, R_PX + 2]
        s = (qx * ux + qy * uy) / rects[r, R_W]
        h = qz / rects[r, R_H]
        if s < 0.0 or s > 1.0 or h < 0.0 or h > 1.0:
            continue
        region = wp.vec4(
            rects[r, R_TEX], rects[r, R_TEX + 1], rects[r, R_TEX + 2], rects[r, R_TEX + 3]
        )
        # texture columns run right to left along u, so the face reads correctly from
        # its left-normal side (where wall-mounted posters are offset to)
        tu = (1.0 - s) * rects[r, R_REP] * region[2]
        tv = (1.0 - h) * rects[r, R_REP + 1] * region[3]
        if sample_alpha(atlas, region, tu, tv) < 128.0:
            continue
        texel = sample_atlas_rgb(atlas, region, tu, tv)
        best_t = t
        hit = int(2)
        col = wp.vec3(
            texel[0] * rects[r, R_TINT],
            texel[1] * rects[r, R_TINT + 1],
            texel[2] * rects[r, R_TINT + 2],
        )

    mask = int(0)
    if hit == 1:
        tg = best_t
        gx = origin[0] + tg * d[0]
        gy = origin[1] + tg * d[1]
        u0 = (gx - map_origin[0]) / map_res
        v0 = (gy - map_origin[1]) / map_res
        # pixel footprint on the ground [m]; grazing rays stretch it
        fp = tg * pixel_angle / wp.sqrt(wp.max(-d[2], 0.02))
        lvl_f = fast_log2(fp / map_res, n_levels - 1)
        l0 = int(wp.floor(lvl_f))
        fr = lvl_f - float(l0)
        col = sample_level(ground, levels, l0, u0, v0)
        if fr > 0.0 and l0 + 1 < n_levels:
            col = col + fr * (sample_level(ground, levels, l0 + 1, u0, v0) - col)
        hi = info.shape[0]
        wi = info.shape[1]
        ci = wp.clamp(int(wp.floor(u0)), 0, wi - 1)
        ri = wp.clamp(int(wp.floor(v0)), 0, hi - 1)
        if int(info[ri, ci, 0]) >= 128:
            mask = int(1)
        m = int(info[ri, ci, 1])
        texel_m = materials[m, 4]
        fade = wp.clamp(1.5 - 0.25 * fp / texel_m, 0.0, 1.0) * materials[m, 5]
        if fade > 0.0:
            region = wp.vec4(materials[m, 0], materials[m, 1], materials[m, 2], materials[m, 3])
            det = sample_atlas_rgb(atlas, region, gx / texel_m, -gy / texel_m)
            for c in range(3):
                col[c] = col[c] * (1.0 + fade * (det[c] / materials[m, 6 + c] - 1.0))
    if hit == 3:
        tc = best_t
        fp = tc * pixel_angle / wp.sqrt(d[2])
        fade = wp.clamp(1.5 - 0.25 * fp / ceiling_texel_m, 0.0, 1.0)
        cx = origin[0] + tc * d[0]
        cy = origin[1] + tc * d[1]
        tex3 = sample_atlas_rgb(atlas, ceiling_region, cx / ceiling_texel_m, cy / ceiling_texel_m)
        col = ceiling_mean + fade * (tex3 - ceiling_mean)
    if hit == 0:
        tu = diamond_angle(d[0], d[1]) * 0.25 * sky_region[2]
        tv = wp.clamp((1.0 - d[2]) * sky_region[3], 0.5, sky_region[3] - 0.5)
        col = sample_atlas_rgb(atlas, sky_region, tu, tv)
    elif fog_m > 0.0:
        x = best_t / fog_m
        f = x / (1.0 + x)  # hyperbolic fog: no exp() per pixel
        col = col + f * (haze - col)

    for c in range(3):
        out_lin[i, j, c] = col[c]
    out_mask[i, j] = wp.uint8(mask)
    if i % LUMA_STRIDE == 0 and j % LUMA_STRIDE == 0:  # metering grid for auto exposure
        wp.atomic_add(luma_sum, 0, 0.299 * col[0] + 0.587 * col[1] + 0.114 * col[2])


@wp.kernel
def exposure_gain(
    luma_sum: wp.array[float],
    n_metered: float,
    ae_strength: float,
    ae_target: float,
    gain: wp.array[float],
):
    """One thread: ``gain[0] = clip((ae_target / mean metered luma) ** ae_strength, 0.5, 2)``.

    ``ae_strength = 0`` gives 1 (fixed exposure).
    """
    g = float(1.0)
    if ae_strength > 0.0:
        mean = wp.max(luma_sum[0] / n_metered, 1.0)
        g = wp.clamp(wp.pow(ae_target / mean, ae_strength), 0.5, 2.0)
    gain[0] = g


@wp.kernel
def expose(
    lin: wp.array3d[float],
    gain: wp.array[float],
    tone: wp.array2d[float],
    noise_sigma: float,
    seed: int,
    out_rgb: wp.array3d[wp.uint8],
):
    """Expose a rendered frame: exposure gain, tone curve, sensor noise, to uint8."""
    i, j = wp.tid()
    g = gain[0]
    col = wp.vec3(lin[i, j, 0] * g, lin[i, j, 1] * g, lin[i, j, 2] * g)
    col = illuminate(col, tone, noise_sigma, seed, i * out_rgb.shape[1] + j)
    for c in range(3):
        out_rgb[i, j, c] = wp.uint8(int(col[c] + 0.5))
