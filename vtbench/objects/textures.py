"""Deterministic, feature-rich texture generators for the procedural stand-ins (cv2 drawing).

Every function takes a ``numpy.random.Generator`` (or a seed) and draws the same pixels for the
same seed. Images are BGR ``uint8`` (cv2.putText needs 8-bit images). The look imitates the real
objects (a red/orange cracker box with a logo block, cracker pictures and small print; a red
chips can with a face logo and a silver lid); the seeded random shapes and gradient noise give
SIFT the dense, non-repeating corners and blobs that printed packaging has.
"""

from __future__ import annotations

import cv2
import numpy as np
from numpy.typing import NDArray

Image = NDArray[np.uint8]
Color = tuple[int, int, int]

FONTS = (
    cv2.FONT_HERSHEY_SIMPLEX,
    cv2.FONT_HERSHEY_DUPLEX,
    cv2.FONT_HERSHEY_COMPLEX,
    cv2.FONT_HERSHEY_TRIPLEX,
    cv2.FONT_HERSHEY_PLAIN,
)
_SYLLABLES = (
    "ba be bi bo bu ca ce ci co cu da de di do du fa fe fi fo ga ge gi go ka ke ki ko la le li lo "
    "lu ma me mi mo mu na ne ni no nu pa pe pi po ra re ri ro ru sa se si so su ta te ti to tu va "
    "ve vi vo za ze zi zo chr str pl gr tr"
).split()


# ------------------------------------------------------------------------------------------
# primitives
# ------------------------------------------------------------------------------------------


def value_noise(h: int, w: int, rng: np.random.Generator, cell: float, octaves: int = 4) -> NDArray[np.float32]:
    """Multi-octave gradient ("value") noise in [0, 1], (h, w) float32: random grids of
    ``cell`` px, ``cell/2`` px, ... upsampled bicubically and summed with halving weights."""
    out = np.zeros((h, w), np.float32)
    amp, total = 1.0, 0.0
    c = float(cell)
    for _ in range(octaves):
        gh, gw = max(2, int(np.ceil(h / c)) + 1), max(2, int(np.ceil(w / c)) + 1)
        grid = rng.random((gh, gw)).astype(np.float32)
        out += amp * cv2.resize(grid, (w, h), interpolation=cv2.INTER_CUBIC)
        total += amp
        amp *= 0.5
        c = max(2.0, c / 2)
    out /= total
    lo, hi = float(out.min()), float(out.max())
    return (out - lo) / max(hi - lo, 1e-6)


def fill(h: int, w: int, color: Color) -> Image:
    img = np.empty((h, w, 3), np.uint8)
    img[:] = color
    return img


def tint_noise(img: Image, rng: np.random.Generator, cell: float, strength: float) -> Image:
    """Modulate brightness by gradient noise (+-strength, fraction of 255)."""
    n = value_noise(img.shape[0], img.shape[1], rng, cell)
    delta = ((n - 0.5) * 2 * strength * 255)[..., None]
    return np.clip(img.astype(np.float32) + delta, 0, 255).astype(np.uint8)


def vertical_gradient(h: int, w: int, top: Color, bottom: Color) -> Image:
    t = np.linspace(0, 1, h, dtype=np.float32)[:, None, None]
    a, b = np.array(top, np.float32), np.array(bottom, np.float32)
    return np.broadcast_to((1 - t) * a + t * b, (h, w, 3)).astype(np.uint8).copy()


def jitter(color: Color, rng: np.random.Generator, amount: int = 30) -> Color:
    c = np.clip(np.array(color) + rng.integers(-amount, amount + 1, 3), 0, 255)
    return int(c[0]), int(c[1]), int(c[2])


def random_word(rng: np.random.Generator, upper: bool = False) -> str:
    w = "".join(rng.choice(_SYLLABLES, size=int(rng.integers(1, 4))))
    return w.upper() if upper else w


def random_sentence(rng: np.random.Generator, n_words: int, upper: bool = False) -> str:
    return " ".join(random_word(rng, upper) for _ in range(n_words))


def scatter_shapes(
    img: Image,
    rng: np.random.Generator,
    n: int,
    size: tuple[int, int],
    palette: list[Color],
    region: tuple[int, int, int, int] | None = None,
    alpha: float = 0.35,
) -> None:
    """Draw ``n`` seeded random circles, rectangles, polylines and triangles, blended with
    ``alpha`` into ``img`` (in place) inside ``region`` = (x0, y0, x1, y1)."""
    h, w = img.shape[:2]
    x0, y0, x1, y1 = region if region is not None else (0, 0, w, h)
    layer = img.copy()
    for _ in range(n):
        col = jitter(palette[int(rng.integers(len(palette)))], rng, 25)
        cx, cy = int(rng.integers(x0, x1)), int(rng.integers(y0, y1))
        s = int(rng.integers(size[0], size[1] + 1))
        kind = int(rng.integers(5))
        th = -1 if rng.random() < 0.6 else int(rng.integers(1, 4))
        if kind == 0:
            cv2.circle(layer, (cx, cy), s // 2, col, th, cv2.LINE_AA)
        elif kind == 1:
            cv2.rectangle(layer, (cx, cy), (cx + s, cy + int(s * rng.uniform(0.3, 1.5))), col, th)
        elif kind == 2:
            pts = np.stack([rng.integers(-s, s, 4) + cx, rng.integers(-s, s, 4) + cy], 1)
            cv2.polylines(layer, [pts.astype(np.int32)], False, col, int(rng.integers(1, 4)), cv2.LINE_AA)
        elif kind == 3:
            pts = np.stack([rng.integers(-s, s, 3) + cx, rng.integers(-s, s, 3) + cy], 1)
            cv2.fillPoly(layer, [pts.astype(np.int32)], col, cv2.LINE_AA)
        else:
            ax = (max(1, s // 2), max(1, int(s * rng.uniform(0.2, 0.6))))
            cv2.ellipse(layer, (cx, cy), ax, float(rng.uniform(0, 180)), 0, 360, col, th, cv2.LINE_AA)
    cv2.addWeighted(layer, alpha, img, 1 - alpha, 0, dst=img)


def put_text(
    img: Image,
    text: str,
    org: tuple[int, int],
    scale: float,
    color: Color,
    thickness: int = 2,
    font: int = cv2.FONT_HERSHEY_DUPLEX,
    outline: Color | None = None,
    outline_extra: int = 4,
) -> None:
    """cv2.putText with an optional outline (drawn first, thicker)."""
    if outline is not None:
        cv2.putText(img, text, org, font, scale, outline, thickness + outline_extra, cv2.LINE_AA)
    cv2.putText(img, text, org, font, scale, color, thickness, cv2.LINE_AA)


def fit_text(
    img: Image,
    text: str,
    box: tuple[int, int, int, int],
    color: Color,
    font: int = cv2.FONT_HERSHEY_DUPLEX,
    thickness_frac: float = 0.08,
    outline: Color | None = None,
) -> None:
    """Draw ``text`` as large as fits the box (x0, y0, x1, y1), centred."""
    x0, y0, x1, y1 = box
    (tw, th), base = cv2.getTextSize(text, font, 1.0, 1)
    scale = min((x1 - x0) / max(tw, 1), (y1 - y0) / max(th + base, 1))
    thick = max(1, int(round(th * scale * thickness_frac)))
    (tw, th), base = cv2.getTextSize(text, font, scale, thick)
    org = (x0 + ((x1 - x0) - tw) // 2, y0 + ((y1 - y0) + th) // 2)
    put_text(img, text, org, scale, color, thick, font, outline, outline_extra=max(2, thick))


def small_print(
    img: Image,
    rng: np.random.Generator,
    box: tuple[int, int, int, int],
    color: Color,
    line_px: int = 16,
    upper: bool = False,
) -> None:
    """Fill a box with lines of seeded pseudo-words (small print, ingredient lists)."""
    x0, y0, x1, y1 = box
    scale = line_px / 30.0
    y = y0 + line_px
    while y < y1:
        words: list[str] = []
        while True:
            cand = " ".join(words + [random_word(rng, upper)])
            (tw, _), _ = cv2.getTextSize(cand, cv2.FONT_HERSHEY_SIMPLEX, scale, 1)
            if tw > x1 - x0:
                break
            words.append(cand.split(" ")[-1])
        cv2.putText(img, " ".join(words), (x0, y), cv2.FONT_HERSHEY_SIMPLEX, scale, color, 1, cv2.LINE_AA)
        y += int(line_px * 1.35)


def barcode(img: Image, rng: np.random.Generator, box: tuple[int, int, int, int]) -> None:
    """A white panel with seeded bars of random widths and digits underneath."""
    x0, y0, x1, y1 = box
    cv2.rectangle(img, (x0, y0), (x1, y1), (255, 255, 255), -1)
    x = x0 + 8
    while x < x1 - 12:
        wbar = int(rng.integers(1, 5))
        if rng.random() < 0.55:
            cv2.rectangle(img, (x, y0 + 6), (x + wbar - 1, y1 - 22), (0, 0, 0), -1)
        x += wbar
    digits = "".join(str(d) for d in rng.integers(0, 10, 12))
    cv2.putText(img, digits, (x0 + 8, y1 - 5), cv2.FONT_HERSHEY_SIMPLEX, (x1 - x0) / 330.0, (0, 0, 0), 1, cv2.LINE_AA)


def nutrition_panel(img: Image, rng: np.random.Generator, box: tuple[int, int, int, int]) -> None:
    """White 'nutrition facts' table: heading, rules, rows of words and numbers."""
    x0, y0, x1, y1 = box
    cv2.rectangle(img, (x0, y0), (x1, y1), (250, 250, 250), -1)
    cv2.rectangle(img, (x0, y0), (x1, y1), (0, 0, 0), 3)
    w = x1 - x0
    fit_text(img, "NUTRITION FACTS", (x0 + 10, y0 + 8, x1 - 10, y0 + 8 + w // 9), (0, 0, 0), cv2.FONT_HERSHEY_TRIPLEX)
    y = y0 + 16 + w // 9
    cv2.line(img, (x0 + 8, y), (x1 - 8, y), (0, 0, 0), 6)
    row = max(14, w // 16)
    while y + row < y1 - 8:
        y += row
        cv2.putText(img, random_sentence(rng, int(rng.integers(1, 3))), (x0 + 12, y - 4), cv2.FONT_HERSHEY_SIMPLEX, row / 34.0, (0, 0, 0), 1, cv2.LINE_AA)
        num = f"{int(rng.integers(0, 400))}{rng.choice(['g', 'mg', '%', ''])}"
        cv2.putText(img, num, (x1 - 12 - int(row * 2.4), y - 4), cv2.FONT_HERSHEY_SIMPLEX, row / 34.0, (0, 0, 0), 2, cv2.LINE_AA)
        cv2.line(img, (x0 + 8, y), (x1 - 8, y), (0, 0, 0), 1 if rng.random() < 0.8 else 3)


def cracker(img: Image, rng: np.random.Generator, centre: tuple[int, int], size: int, angle: float) -> None:
    """One square baked cracker: rounded golden square, browned edges, docking holes, crumbs."""
    cx, cy = centre
    s = size
    rect = ((float(cx), float(cy)), (float(s), float(s)), float(angle))
    pts = cv2.boxPoints(rect).astype(np.int32)
    shadow = pts + np.array([s // 14 + 2, s // 14 + 2], np.int32)
    cv2.fillConvexPoly(img, shadow, (20, 30, 90), cv2.LINE_AA)
    base = jitter((40, 140, 235), rng, 18)  # golden orange (BGR)
    cv2.fillConvexPoly(img, pts, base, cv2.LINE_AA)
    cv2.polylines(img, [pts], True, jitter((20, 80, 170), rng, 15), max(2, s // 18), cv2.LINE_AA)
    # browned speckles
    for _ in range(int(s * 0.8)):
        u, v = rng.uniform(-0.42, 0.42, 2) * s
        ca, sa = np.cos(np.radians(angle)), np.sin(np.radians(angle))
        p = (int(cx + ca * u - sa * v), int(cy + sa * u + ca * v))
        cv2.circle(img, p, int(rng.integers(1, max(2, s // 25))), jitter((30, 105, 200), rng, 25), -1)
    # docking holes: 3x3 grid
    for i in (-1, 0, 1):
        for j in (-1, 0, 1):
            u, v = i * s * 0.27, j * s * 0.27
            ca, sa = np.cos(np.radians(angle)), np.sin(np.radians(angle))
            p = (int(cx + ca * u - sa * v), int(cy + sa * u + ca * v))
            cv2.circle(img, p, max(2, s // 22), (15, 60, 130), -1, cv2.LINE_AA)


def chip(img: Image, rng: np.random.Generator, centre: tuple[int, int], size: int, angle: float) -> None:
    """One saddle-shaped potato chip: yellow ellipse with shading and seasoning dots."""
    ax = (size // 2, int(size * rng.uniform(0.3, 0.4)))
    cv2.ellipse(img, (centre[0] + 4, centre[1] + 5), ax, angle, 0, 360, (20, 40, 110), -1, cv2.LINE_AA)
    cv2.ellipse(img, centre, ax, angle, 0, 360, jitter((80, 205, 245), rng, 15), -1, cv2.LINE_AA)
    cv2.ellipse(img, centre, (ax[0] * 3 // 4, ax[1] // 2), angle, 200, 340, (140, 235, 255), max(2, size // 20), cv2.LINE_AA)
    for _ in range(size // 4):
        u, v = rng.uniform(-0.7, 0.7) * ax[0], rng.uniform(-0.6, 0.6) * ax[1]
        ca, sa = np.cos(np.radians(angle)), np.sin(np.radians(angle))
        cv2.circle(img, (int(centre[0] + ca * u - sa * v), int(centre[1] + sa * u + ca * v)), 1 + int(rng.integers(2)), jitter((40, 120, 200), rng, 30), -1)


def face_logo(img: Image, centre: tuple[int, int], r: int) -> None:
    """A face-like mascot logo: round face, hair parting, eyebrows, eyes, big moustache, bow tie."""
    cx, cy = centre
    cv2.circle(img, (cx, cy), int(r * 1.18), (255, 255, 255), -1, cv2.LINE_AA)
    cv2.circle(img, (cx, cy), r, (150, 200, 245), -1, cv2.LINE_AA)  # skin (BGR)
    cv2.circle(img, (cx, cy), r, (20, 20, 20), max(2, r // 25), cv2.LINE_AA)
    # hair with a middle parting
    cv2.ellipse(img, (cx - r // 4, cy - int(r * 0.62)), (r // 2, r // 4), -15, 180, 360, (20, 20, 30), -1, cv2.LINE_AA)
    cv2.ellipse(img, (cx + r // 4, cy - int(r * 0.62)), (r // 2, r // 4), 15, 180, 360, (20, 20, 30), -1, cv2.LINE_AA)
    cv2.line(img, (cx, cy - int(r * 0.95)), (cx, cy - int(r * 0.55)), (150, 200, 245), max(2, r // 20))
    # eyebrows and eyes
    for sgn in (-1, 1):
        ex = cx + sgn * int(r * 0.35)
        cv2.ellipse(img, (ex, cy - int(r * 0.28)), (r // 5, r // 12), 0, 180, 360, (20, 20, 30), max(3, r // 14), cv2.LINE_AA)
        cv2.circle(img, (ex, cy - int(r * 0.08)), max(3, r // 11), (20, 20, 20), -1, cv2.LINE_AA)
        cv2.circle(img, (ex + r // 30, cy - int(r * 0.11)), max(1, r // 35), (255, 255, 255), -1, cv2.LINE_AA)
    # nose
    cv2.ellipse(img, (cx, cy + int(r * 0.12)), (r // 9, r // 7), 0, 0, 360, (110, 150, 220), -1, cv2.LINE_AA)
    # moustache: two big swoops
    for sgn in (-1, 1):
        pts = np.array(
            [
                [cx, cy + int(r * 0.25)],
                [cx + sgn * int(r * 0.35), cy + int(r * 0.22)],
                [cx + sgn * int(r * 0.72), cy + int(r * 0.38)],
                [cx + sgn * int(r * 0.80), cy + int(r * 0.22)],
                [cx + sgn * int(r * 0.55), cy + int(r * 0.50)],
                [cx + sgn * int(r * 0.20), cy + int(r * 0.45)],
                [cx, cy + int(r * 0.40)],
            ],
            np.int32,
        )
        cv2.fillPoly(img, [pts], (25, 25, 35), cv2.LINE_AA)
    # smile and bow tie
    cv2.ellipse(img, (cx, cy + int(r * 0.55)), (r // 4, r // 10), 0, 0, 180, (40, 40, 160), max(2, r // 25), cv2.LINE_AA)
    by = cy + int(r * 1.05)
    cv2.fillPoly(img, [np.array([[cx, by], [cx - r // 2, by - r // 6], [cx - r // 2, by + r // 6]], np.int32)], (30, 30, 200), cv2.LINE_AA)
    cv2.fillPoly(img, [np.array([[cx, by], [cx + r // 2, by - r // 6], [cx + r // 2, by + r // 6]], np.int32)], (30, 30, 200), cv2.LINE_AA)
    cv2.circle(img, (cx, by), r // 10, (20, 20, 150), -1, cv2.LINE_AA)


def waves(img: Image, rng: np.random.Generator, box: tuple[int, int, int, int], color: Color, n: int) -> None:
    """Sinusoidal bands with seeded phases and periods."""
    x0, y0, x1, y1 = box
    xs = np.arange(x0, x1, 3)
    for k in range(n):
        yc = y0 + (k + 0.5) * (y1 - y0) / n
        amp = rng.uniform(4, 18)
        per = rng.uniform(60, 240)
        ph = rng.uniform(0, 2 * np.pi)
        ys = yc + amp * np.sin(2 * np.pi * xs / per + ph)
        pts = np.stack([xs, ys], 1).astype(np.int32)
        cv2.polylines(img, [pts], False, jitter(color, rng, 25), int(rng.integers(2, 7)), cv2.LINE_AA)


# ------------------------------------------------------------------------------------------
# atlas packing
# ------------------------------------------------------------------------------------------


def pack_atlas(
    images: dict[str, Image], pad: int = 8, max_width: int | None = None
) -> tuple[Image, dict[str, tuple[int, int, int, int]]]:
    """Shelf-pack images (tallest first) into one atlas.

    Returns the atlas (H, W, 3) and per image its rectangle (x0, y0, w, h) in pixels (row 0 at
    the top). Each image is surrounded by ``pad`` pixels of its own replicated border, so bilinear
    texture lookups near a rectangle's edge never bleed a neighbour's colour.
    """
    names = sorted(images, key=lambda k: (-images[k].shape[0], k))
    sizes = {n: (images[n].shape[0] + 2 * pad, images[n].shape[1] + 2 * pad) for n in names}

    def shelf(limit: int) -> tuple[dict[str, tuple[int, int]], int, int]:
        placed: dict[str, tuple[int, int]] = {}
        x = y = shelf_h = width = 0
        for n in names:
            h, w = sizes[n]
            if x + w > limit and x > 0:
                x, y, shelf_h = 0, y + shelf_h, 0
            placed[n] = (x, y)
            x += w
            shelf_h = max(shelf_h, h)
            width = max(width, x)
        return placed, width, y + shelf_h

    if max_width is not None:
        placed, width, height = shelf(max_width)
    else:  # try every break point and keep the one with the shortest longer side
        widest = max(w for _, w in sizes.values())
        cands = {widest, sum(w for _, w in sizes.values())}
        acc = 0
        for n in names:
            acc += sizes[n][1]
            cands.add(max(acc, widest))
        best = None
        for limit in sorted(cands):
            placed_c, w_c, h_c = shelf(limit)
            score = (max(w_c, h_c), w_c * h_c)
            if best is None or score < best[0]:
                best = (score, placed_c, w_c, h_c)
        assert best is not None  # cands is never empty
        _, placed, width, height = best
    atlas = np.zeros((height, width, 3), np.uint8)
    rects: dict[str, tuple[int, int, int, int]] = {}
    for n in names:
        im = images[n]
        px, py = placed[n]
        padded = cv2.copyMakeBorder(im, pad, pad, pad, pad, cv2.BORDER_REPLICATE)
        atlas[py : py + padded.shape[0], px : px + padded.shape[1]] = padded
        rects[n] = (px + pad, py + pad, im.shape[1], im.shape[0])
    return atlas, rects


# ------------------------------------------------------------------------------------------
# cracker box
# ------------------------------------------------------------------------------------------

RED: Color = (35, 30, 200)
DARK_RED: Color = (25, 20, 130)
ORANGE: Color = (20, 120, 240)
YELLOW: Color = (40, 220, 255)
WHITE: Color = (255, 255, 255)
BLACK: Color = (10, 10, 10)


def _box_background(h: int, w: int, rng: np.random.Generator) -> Image:
    img = vertical_gradient(h, w, (30, 40, 215), (25, 20, 160))
    img = tint_noise(img, rng, cell=max(8, w / 12), strength=0.10)
    scatter_shapes(img, rng, n=int(h * w / 2500), size=(6, max(8, w // 14)),
                   palette=[ORANGE, DARK_RED, YELLOW, (60, 60, 230), WHITE], alpha=0.30)
    return img


def cracker_front(h: int, w: int, rng: np.random.Generator, title: str = "CRAK-ITS") -> Image:
    img = _box_background(h, w, rng)
    # logo block: yellow banner with a black outline, big outlined title
    bx0, by0, bx1, by1 = int(w * 0.05), int(h * 0.04), int(w * 0.95), int(h * 0.28)
    cv2.rectangle(img, (bx0 + 8, by0 + 8), (bx1 + 8, by1 + 8), BLACK, -1)
    cv2.rectangle(img, (bx0, by0), (bx1, by1), YELLOW, -1)
    cv2.rectangle(img, (bx0, by0), (bx1, by1), DARK_RED, max(3, w // 120))
    scatter_shapes(img, rng, 60, (4, 20), [ORANGE, WHITE], (bx0, by0, bx1, by1), alpha=0.25)
    fit_text(img, title, (bx0 + w // 40, by0 + h // 60, bx1 - w // 40, by0 + int((by1 - by0) * 0.72)),
             RED, cv2.FONT_HERSHEY_TRIPLEX, 0.12, outline=BLACK)
    fit_text(img, "BAKED SNACK CRACKERS", (bx0 + w // 8, by0 + int((by1 - by0) * 0.74), bx1 - w // 8, by1 - h // 80),
             BLACK, cv2.FONT_HERSHEY_DUPLEX)
    # flavour ribbon
    ry0, ry1 = int(h * 0.30), int(h * 0.37)
    cv2.rectangle(img, (0, ry0), (w, ry1), WHITE, -1)
    fit_text(img, "ORIGINAL  *  MADE WITH REAL CHEESE", (w // 20, ry0 + 4, w - w // 20, ry1 - 4), DARK_RED, cv2.FONT_HERSHEY_COMPLEX)
    # pile of crackers
    s = w // 5
    for _ in range(40):
        cx = int(rng.uniform(0.05, 0.95) * w)
        cy = int(rng.uniform(0.47, 0.84) * h)
        cracker(img, rng, (cx, cy), int(s * rng.uniform(0.75, 1.15)), float(rng.uniform(0, 90)))
    # badge
    c = (int(w * 0.80), int(h * 0.45))
    cv2.circle(img, c, w // 8, WHITE, -1, cv2.LINE_AA)
    cv2.circle(img, c, w // 8, DARK_RED, 4, cv2.LINE_AA)
    fit_text(img, "100%", (c[0] - w // 11, c[1] - w // 14, c[0] + w // 11, c[1]), DARK_RED)
    fit_text(img, "REAL", (c[0] - w // 14, c[1] + 4, c[0] + w // 14, c[1] + w // 16), DARK_RED)
    # bottom band with net weight and small print
    cv2.rectangle(img, (0, int(h * 0.88)), (w, h), DARK_RED, -1)
    fit_text(img, "NET WT 12.4 OZ (351g)", (w // 20, int(h * 0.895), w // 2, int(h * 0.935)), WHITE)
    small_print(img, rng, (w // 20, int(h * 0.94), w - w // 20, h - 6), WHITE, line_px=max(10, h // 90))
    fit_text(img, "FAMILY SIZE", (int(w * 0.55), int(h * 0.895), w - w // 20, int(h * 0.935)), YELLOW)
    return img


def cracker_back(h: int, w: int, rng: np.random.Generator) -> Image:
    img = _box_background(h, w, rng)
    fit_text(img, "CRAK-ITS", (w // 10, h // 40, w - w // 10, h // 9), YELLOW, cv2.FONT_HERSHEY_TRIPLEX, 0.12, outline=BLACK)
    nutrition_panel(img, rng, (w // 20, int(h * 0.13), int(w * 0.55), int(h * 0.62)))
    # recipe / story column
    cv2.rectangle(img, (int(w * 0.58), int(h * 0.13)), (w - w // 20, int(h * 0.62)), (40, 200, 250), -1)
    small_print(img, rng, (int(w * 0.60), int(h * 0.14), w - w // 20 - 6, int(h * 0.61)), BLACK, line_px=max(12, h // 80))
    # serving suggestion: bowl of crackers
    c = (w // 2, int(h * 0.76))
    cv2.ellipse(img, (c[0], c[1] + h // 30), (w // 3, h // 14), 0, 0, 180, (200, 200, 200), -1, cv2.LINE_AA)
    for _ in range(18):
        cracker(img, rng, (int(c[0] + rng.uniform(-0.28, 0.28) * w), int(c[1] + rng.uniform(-0.05, 0.04) * h)),
                int(w * rng.uniform(0.08, 0.12)), float(rng.uniform(0, 90)))
    barcode(img, rng, (int(w * 0.62), int(h * 0.86), w - w // 20, h - h // 60))
    small_print(img, rng, (w // 20, int(h * 0.86), int(w * 0.58), h - 6), WHITE, line_px=max(10, h // 95), upper=True)
    return img


def cracker_side(h: int, w: int, rng: np.random.Generator, which: int) -> Image:
    """A narrow side panel (h tall, w wide); text runs along the long (vertical) axis."""
    img = _box_background(h, w, rng)
    # draw the long texts on a rotated canvas so they read bottom-to-top
    rot = np.ascontiguousarray(np.rot90(img, 3))  # (w, h): rotated 90 deg clockwise
    H2, W2 = rot.shape[:2]
    fit_text(rot, "CRAK-ITS", (W2 // 20, H2 // 12, W2 // 2, H2 // 2), YELLOW, cv2.FONT_HERSHEY_TRIPLEX, 0.12, outline=BLACK)
    if which == 0:
        fit_text(rot, "INGREDIENTS", (int(W2 * 0.55), H2 // 14, W2 - W2 // 20, H2 // 3), WHITE)
        small_print(rot, rng, (int(W2 * 0.55), H2 // 3 + 4, W2 - W2 // 20, H2 - 6), WHITE, line_px=max(10, H2 // 14))
    else:
        nutrition_panel(rot, rng, (int(W2 * 0.55), 6, W2 - W2 // 20, H2 - 6))
    small_print(rot, rng, (W2 // 20, H2 // 2 + 6, W2 // 2, H2 - 6), (220, 230, 255), line_px=max(10, H2 // 12))
    return np.ascontiguousarray(np.rot90(rot, 1))


def cracker_end(h: int, w: int, rng: np.random.Generator, top: bool) -> Image:
    """Top or bottom flap (h = box depth, w = box width): stripes, flap seam, text, busy but with
    room for an AprilTag in the middle (the simulator may glue one there)."""
    img = _box_background(h, w, rng)
    waves(img, rng, (0, 0, w, h), ORANGE, 6)
    cv2.line(img, (0, h // 2), (w, h // 2), DARK_RED, 3)
    if top:
        fit_text(img, "OPEN HERE", (w // 30, h // 12, w // 4, h // 3), WHITE, outline=DARK_RED)
        fit_text(img, "CRAK-ITS", (int(w * 0.70), int(h * 0.62), w - w // 30, int(h * 0.92)), YELLOW, outline=BLACK)
    else:
        fit_text(img, "BEST BEFORE 2027 08 14", (w // 30, h // 12, w // 2, h // 3), WHITE)
        barcode(img, rng, (int(w * 0.60), int(h * 0.55), w - w // 30, h - h // 12))
    small_print(img, rng, (w // 30, int(h * 0.62), int(w * 0.5), h - 6), WHITE, line_px=max(10, h // 12))
    return img


# ------------------------------------------------------------------------------------------
# chips can
# ------------------------------------------------------------------------------------------


def chips_label(h: int, w: int, rng: np.random.Generator) -> Image:
    """The can's wrap-around label: u = angle / 2 pi (w px), v = height (h px)."""
    img = vertical_gradient(h, w, (40, 35, 210), (20, 15, 150))
    img = tint_noise(img, rng, cell=max(8, w / 25), strength=0.08)
    scatter_shapes(img, rng, n=int(h * w / 1100), size=(5, max(8, w // 45)),
                   palette=[DARK_RED, (60, 60, 240), YELLOW, WHITE, (20, 20, 90)], alpha=0.42)
    # a band of small print just above the bottom waves, all the way round
    small_print(img, rng, (w // 100, int(h * 0.125), w - w // 100, int(h * 0.135)), (200, 220, 255), line_px=max(10, h // 110), upper=True)
    waves(img, rng, (0, int(h * 0.02), w, int(h * 0.12)), YELLOW, 4)
    waves(img, rng, (0, int(h * 0.88), w, int(h * 0.98)), WHITE, 4)
    # front (u around 0.25): mascot face, brand, flavour banner, chips
    fx = w // 4
    fit_text(img, "CRISPERS", (fx - w // 7, int(h * 0.14), fx + w // 7, int(h * 0.25)), WHITE, cv2.FONT_HERSHEY_TRIPLEX, 0.12, outline=BLACK)
    face_logo(img, (fx, int(h * 0.38)), int(w * 0.075))
    cv2.rectangle(img, (fx - w // 7, int(h * 0.53)), (fx + w // 7, int(h * 0.60)), WHITE, -1)
    fit_text(img, "ORIGINAL", (fx - w // 8, int(h * 0.535), fx + w // 8, int(h * 0.595)), DARK_RED, cv2.FONT_HERSHEY_COMPLEX)
    for _ in range(14):
        chip(img, rng, (int(fx + rng.uniform(-0.13, 0.13) * w), int(rng.uniform(0.64, 0.82) * h)),
             int(w * rng.uniform(0.05, 0.08)), float(rng.uniform(0, 180)))
    fit_text(img, "NET WT 5.2 OZ (149g)", (fx - w // 8, int(h * 0.83), fx + w // 8, int(h * 0.87)), WHITE)
    # back (u around 0.75): nutrition facts, barcode, small print
    bx = 3 * w // 4
    nutrition_panel(img, rng, (bx - w // 7, int(h * 0.14), bx + w // 90, int(h * 0.62)))
    small_print(img, rng, (bx + w // 50, int(h * 0.14), bx + w // 6, int(h * 0.62)), WHITE, line_px=max(11, h // 85))
    barcode(img, rng, (bx - w // 16, int(h * 0.66), bx + w // 16, int(h * 0.76)))
    small_print(img, rng, (bx - w // 7, int(h * 0.78), bx + w // 7, int(h * 0.87)), WHITE, line_px=max(10, h // 95), upper=True)
    # sides (u around 0 and 0.5): vertical brand names and chips
    for sx in (w // 2, 0):
        for k in range(5):
            cx = int(sx + rng.uniform(-0.06, 0.06) * w) % w
            chip(img, rng, (cx, int(h * (0.18 + 0.14 * k))), int(w * 0.05), float(rng.uniform(0, 180)))
    rot = np.ascontiguousarray(np.rot90(img, 1))  # text reading bottom-to-top at u = 0.5
    H2, W2 = rot.shape[:2]
    cy = H2 - w // 2
    fit_text(rot, "STACKED CRISPS", (int(W2 * 0.2), cy - w // 30, int(W2 * 0.8), cy + w // 30), YELLOW, cv2.FONT_HERSHEY_DUPLEX, 0.1, outline=BLACK)
    img = np.ascontiguousarray(np.rot90(rot, 3))
    return img


def metal_lid(d: int, rng: np.random.Generator, top: bool) -> Image:
    """Silver lid (d x d px, circle inscribed): brushed radial noise, rim rings, embossed text.

    The top lid keeps its central area plain enough for a glued AprilTag but busy at the rim."""
    n = value_noise(d, d, rng, cell=d / 30, octaves=5)
    yy, xx = np.mgrid[0:d, 0:d].astype(np.float32)
    r = np.hypot(xx - d / 2, yy - d / 2) / (d / 2)
    ang = np.arctan2(yy - d / 2, xx - d / 2)
    brushed = 0.5 + 0.5 * np.sin(ang * 90 + n * 6)
    g = 150 + 55 * n + 25 * brushed - 30 * r
    img = np.clip(np.stack([g + 8, g + 4, g], -1), 0, 255).astype(np.uint8)
    c = (d // 2, d // 2)
    for rr, th in ((0.98, 6), (0.90, 3), (0.84, 2), (0.55, 2)):
        cv2.circle(img, c, int(rr * d / 2), (90, 90, 95), th, cv2.LINE_AA)
    # ring of embossed text and tick marks between r = 0.6 and 0.82
    for k in range(36):
        a = 2 * np.pi * k / 36
        p0 = (int(c[0] + np.cos(a) * d * 0.42), int(c[1] + np.sin(a) * d * 0.42))
        p1 = (int(c[0] + np.cos(a) * d * 0.45), int(c[1] + np.sin(a) * d * 0.45))
        cv2.line(img, p0, p1, (70, 70, 80), 2, cv2.LINE_AA)
    label = "RECYCLE  PULL TAB  SEALED FRESH  " if top else "LOT 0814 2027  BEST BY  MADE IN USA  "
    for k, ch in enumerate(label):
        a = 2 * np.pi * k / len(label)
        p = (int(c[0] + np.cos(a) * d * 0.33) - 6, int(c[1] + np.sin(a) * d * 0.33) + 6)
        cv2.putText(img, ch, p, cv2.FONT_HERSHEY_SIMPLEX, d / 900, (60, 60, 70), 2, cv2.LINE_AA)
    scatter_shapes(img, rng, n=d // 3, size=(3, max(4, d // 40)), palette=[(200, 200, 205), (100, 100, 110), (40, 40, 200)], alpha=0.3)
    if top:
        cv2.circle(img, (c[0], int(c[1] - d * 0.38)), d // 22, (60, 60, 200), -1, cv2.LINE_AA)  # pull tab
        fit_text(img, "CRISPERS", (int(d * 0.3), int(d * 0.72), int(d * 0.7), int(d * 0.8)), (40, 40, 190))
    return img
