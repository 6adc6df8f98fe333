//! The layouts of the built-in scenes: where each object of the desk, the shelf and the wall
//! stands, and what it is called (scene edits name them).

use nalgebra::Point3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::*;

/// A room with a desk: monitor, keyboard, books, mug, can, papers, a box, a poster. Returns the
/// default eye and target.
pub(super) fn build_desk(b: &mut Builder) -> (Point3<f64>, Point3<f64>) {
    b.room_with([-2.0, -1.5, 0.0], [2.0, 1.6, 2.5], COARSE_TEXEL);
    let (top, fine) = (0.76, FINE_TEXEL);
    b.named("desk").block_with(Block::new([-0.75, 0.55, 0.72], [0.75, 1.35, top]), ALL_FACES, fine, WOOD);
    for (x, y) in [(-0.72, 0.58), (0.67, 0.58), (-0.72, 1.27), (0.67, 1.27)] {
        b.block_with(Block::new([x, y, 0.0], [x + 0.05, y + 0.05, 0.72]), NO_BOTTOM, COARSE_TEXEL, METAL);
    }
    b.block_with(Block::new([-0.7, 1.28, 0.3], [0.7, 1.3, 0.72]), ALL_FACES, COARSE_TEXEL, WOOD);
    // Monitor: foot, neck, screen.
    b.named("monitor").block_with(Block::new([-0.1, 1.1, top], [0.1, 1.25, top + 0.015]), NO_BOTTOM, fine, METAL);
    b.block_with(Block::new([-0.025, 1.18, top + 0.015], [0.025, 1.21, 0.98]), ALL_FACES, fine, METAL);
    b.block_with(Block::new([-0.3, 1.12, 0.95], [0.3, 1.16, 1.28]).yawed(-4.0), ALL_FACES, fine, PRINTED);
    // Keyboard with keys in relief.
    b.named("keyboard").block_with(Block::new([-0.22, 0.62, top], [0.22, 0.78, top + 0.02]), NO_BOTTOM, fine, PLASTIC);
    const KEY: f64 = 0.024;
    const KEY_PITCH: f64 = 0.03;
    for row in 0..4 {
        for col in 0..14 {
            let (x, y) = (-0.21 + col as f64 * KEY_PITCH, 0.635 + row as f64 * KEY_PITCH);
            b.block_with(Block::new([x, y, top + 0.02], [x + KEY, y + KEY, top + 0.028]), NO_BOTTOM, fine, PLASTIC);
        }
    }
    // A stack of books, each turned a little.
    for (i, yaw) in [8.0, -5.0, 14.0].iter().enumerate() {
        let z = top + 0.035 * i as f64;
        b.named(&format!("book{}", i + 1)).block_with(
            Block::new([-0.62, 0.68, z], [-0.36, 0.88, z + 0.035]).yawed(*yaw),
            NO_BOTTOM,
            fine,
            PRINTED,
        );
    }
    b.named("mug").prism_with([0.36, 0.78, top], 0.04, 0.1, fine, PRINTED);
    b.named("can").prism_with([0.55, 1.02, top], 0.033, 0.12, fine, METAL);
    let papers = Block::new([0.03, 0.84, top], [0.24, 1.14, top + 0.0015]).yawed(12.0);
    b.named("papers").block_with(papers, NO_BOTTOM, fine, PRINTED);
    let cardboard = Block::new([-0.55, 1.0, top], [-0.3, 1.2, top + 0.12]).yawed(-20.0);
    b.named("box").block_with(cardboard, NO_BOTTOM, fine, CARDBOARD);
    let printed = Block::new([0.25, 1.1, top], [0.45, 1.25, top + 0.08]).yawed(25.0);
    b.named("box2").block_with(printed, NO_BOTTOM, fine, PRINTED);
    b.named("poster").block_with(Block::new([-0.6, 1.585, 1.3], [0.05, 1.6, 1.95]), NO_BACK, MID_TEXEL, PRINTED);
    (Point3::new(0.1, -0.1, 1.35), Point3::new(0.0, 1.0, 0.8))
}

/// A shelving unit with open bins holding boxes and cans, as in picking and stowing.
pub(super) fn build_shelf(b: &mut Builder) -> (Point3<f64>, Point3<f64>) {
    b.room_with([-2.0, -1.0, 0.0], [2.0, 2.0, 2.6], MID_TEXEL);
    let (x0, x1, y0, y1) = (-0.7, 0.7, 1.55, 1.95);
    const PANEL: f64 = 0.02;
    const HEIGHT: f64 = 1.9;
    b.named("shelf").block_with(Block::new([x0, y0, 0.0], [x0 + PANEL, y1, HEIGHT]), NO_BOTTOM, MID_TEXEL, WOOD);
    b.block_with(Block::new([x1 - PANEL, y0, 0.0], [x1, y1, HEIGHT]), NO_BOTTOM, MID_TEXEL, WOOD);
    b.block_with(Block::new([x0 + PANEL, y1 - PANEL, 0.0], [x1 - PANEL, y1, HEIGHT]), NO_BOTTOM, MID_TEXEL, WOOD);
    let mut layout = ChaCha8Rng::seed_from_u64(LAYOUT_SEED);
    let (mut bins, mut boxes, mut cans) = (0, 0, 0);
    for level in [0.1, 0.55, 1.0, 1.45, 1.86] {
        b.named("shelf").block_with(
            Block::new([x0 + PANEL, y0, level], [x1 - PANEL, y1 - PANEL, level + PANEL]),
            ALL_FACES,
            MID_TEXEL,
            WOOD,
        );
        if level > 1.8 {
            continue;
        }
        // Three open bins per plank: floor, low front lip, high back and sides.
        const WALL: f64 = 0.008;
        const BIN_WIDTH: f64 = 0.42;
        let z = level + PANEL;
        for i in 0..3 {
            let bx = x0 + PANEL + 0.02 + i as f64 * (BIN_WIDTH + 0.02);
            let (bx1, by0, by1) = (bx + BIN_WIDTH, y0 + 0.02, y1 - PANEL - 0.01);
            let depth = 0.2;
            bins += 1;
            b.named(&format!("bin{bins}")).block_with(
                Block::new([bx, by0, z], [bx1, by1, z + WALL]),
                NO_BOTTOM,
                FINE_TEXEL,
                PLASTIC,
            );
            b.block_with(Block::new([bx, by0, z], [bx1, by0 + WALL, z + 0.1]), NO_BOTTOM, FINE_TEXEL, PLASTIC);
            b.block_with(Block::new([bx, by1 - WALL, z], [bx1, by1, z + depth]), NO_BOTTOM, FINE_TEXEL, PLASTIC);
            b.block_with(Block::new([bx, by0, z], [bx + WALL, by1, z + depth]), NO_BOTTOM, FINE_TEXEL, PLASTIC);
            b.block_with(Block::new([bx1 - WALL, by0, z], [bx1, by1, z + depth]), NO_BOTTOM, FINE_TEXEL, PLASTIC);
            for _ in 0..layout.random_range(2..5) {
                let (w, d, h): (f64, f64, f64) =
                    (layout.random_range(0.05..0.14), layout.random_range(0.05..0.14), layout.random_range(0.04..0.3));
                let cx = layout.random_range(bx + WALL + 0.08..bx1 - WALL - 0.08);
                let cy = layout.random_range(by0 + 0.08..by1 - 0.08);
                let zb = z + WALL;
                if layout.random_bool(0.3) {
                    cans += 1;
                    b.named(&format!("can{cans}")).prism_with([cx, cy, zb], 0.5 * w.min(d), h, FINE_TEXEL, PRINTED);
                } else {
                    let yaw = layout.random_range(-30.0..30.0);
                    let block =
                        Block::new([cx - 0.5 * w, cy - 0.5 * d, zb], [cx + 0.5 * w, cy + 0.5 * d, zb + h]).yawed(yaw);
                    boxes += 1;
                    b.named(&format!("box{boxes}")).block_with(
                        block,
                        NO_BOTTOM,
                        FINE_TEXEL,
                        if layout.random_bool(0.5) { CARDBOARD } else { PRINTED },
                    );
                }
            }
        }
    }
    (Point3::new(0.15, 0.45, 1.25), Point3::new(0.0, 1.75, 0.85))
}

/// A brick facade with protruding bricks, framed windows with sills and a drain pipe.
pub(super) fn build_wall(b: &mut Builder) -> (Point3<f64>, Point3<f64>) {
    const FACADE_Y: f64 = 2.3;
    b.room_with([-3.0, -1.0, 0.0], [3.0, FACADE_Y, 3.0], MID_TEXEL);
    let windows = [(-1.2, -0.5, 1.0, 2.0), (0.3, 1.0, 1.0, 2.0)];
    const FRAME: f64 = 0.05;
    const FRAME_DEPTH: f64 = 0.04;
    let fy = FACADE_Y;
    for (i, &(wx0, wx1, wz0, wz1)) in windows.iter().enumerate() {
        b.named(&format!("window{}", i + 1)).block_with(
            Block::new([wx0, fy - 0.003, wz0], [wx1, fy, wz1]),
            NO_BACK,
            MID_TEXEL,
            GLASS,
        );
        let frame = |x0: f64, x1: f64, z0: f64, z1: f64| Block::new([x0, fy - FRAME_DEPTH, z0], [x1, fy, z1]);
        let mid = 0.5 * (wx0 + wx1);
        for block in [
            frame(wx0 - FRAME, wx0, wz0, wz1),
            frame(wx1, wx1 + FRAME, wz0, wz1),
            frame(wx0 - FRAME, wx1 + FRAME, wz1, wz1 + FRAME),
            frame(mid - 0.5 * FRAME, mid + 0.5 * FRAME, wz0, wz1),
            frame(wx0, wx1, 0.5 * (wz0 + wz1), 0.5 * (wz0 + wz1) + 0.5 * FRAME),
        ] {
            b.block_with(block, NO_BACK, MID_TEXEL, PAINT);
        }
        b.block_with(Block::new([wx0 - 0.1, fy - 0.09, wz0 - 0.05], [wx1 + 0.1, fy, wz0]), NO_BACK, MID_TEXEL, METAL);
    }
    const BRICK_W: f64 = 0.215;
    const BRICK_H: f64 = 0.065;
    const MORTAR: f64 = 0.01;
    let mut layout = ChaCha8Rng::seed_from_u64(LAYOUT_SEED);
    let in_window = |x: f64, z: f64| {
        windows.iter().any(|&(x0, x1, z0, z1)| {
            x + BRICK_W > x0 - FRAME - 0.1 && x < x1 + FRAME + 0.1 && z + BRICK_H > z0 - 0.05 && z < z1 + FRAME
        })
    };
    let mut z = 0.25;
    let mut row = 0;
    while z < 2.6 {
        let mut x = -1.7 + if row % 2 == 0 { 0.0 } else { 0.5 * (BRICK_W + MORTAR) };
        while x < 1.5 {
            if !in_window(x, z) {
                let out = layout.random_range(0.006..0.03);
                let block = Block::new([x, fy - out, z], [x + BRICK_W, fy, z + BRICK_H]);
                b.named("bricks").block_with(block, NO_BACK, MID_TEXEL, BRICK);
            }
            x += BRICK_W + MORTAR;
        }
        z += BRICK_H + MORTAR;
        row += 1;
    }
    b.named("pipe").prism_with([0.0, fy - 0.06, 0.0], 0.04, 3.0, MID_TEXEL, METAL);
    (Point3::new(0.4, 0.3, 1.5), Point3::new(-0.1, FACADE_Y, 1.4))
}
