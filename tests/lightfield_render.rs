//! The light-field renderer (`lightfield::render`): exact disparity
//! against the layers' own sampler and a direct evaluation of the
//! texture, the reference plane, occlusion and box sides by the ray
//! geometry, the aperture's blur, thread-count independence, bad scenes,
//! and the file job on real files (the repository's sample included).

use l3d_hdr::display::{Display, DisplayFile, DisplayOverrides};
use l3d_hdr::error::Error;
use l3d_hdr::lightfield::render::{
    self, disparity_px_per_view, view_file_name, Aperture, BoxObject, Checker, ImageTexture,
    LightFieldRecord, Noise, Object, PlaneObject, RenderConfig, Rgb, Scene, StripeOrientation,
    Stripes, Texture, TextureImage, TextureImages,
};
use l3d_hdr::lightfield::{LightField, ReferencePlane};
use l3d_hdr::model::{shift_px, view_angles_deg, Interp1};
use std::path::{Path, PathBuf};

/// The Layered 3D light-field prototype: 0.149 mm pixels, acrylic, 7 x 7
/// views over 10 degrees, layers 3.125 mm apart.
fn paper_lf5() -> Display {
    DisplayFile::preset("paper-lf-5")
        .unwrap()
        .resolve(&DisplayOverrides::default())
        .unwrap()
}

/// The same stack in air over 30 degrees (5 degrees a view step): shifts
/// of several pixels, so that geometry shows at small sizes.
fn wide() -> Display {
    DisplayFile::preset("paper-lf-5")
        .unwrap()
        .resolve(&DisplayOverrides {
            fov_deg: Some(30.0),
            spacer_index: Some(1.0),
            ..Default::default()
        })
        .unwrap()
}

fn scene(width: usize, height: usize, aperture: Aperture, objects: Vec<Object>) -> Scene {
    Scene {
        version: 1,
        width,
        height,
        background: [0.0; 3],
        aperture,
        objects,
    }
}

fn plane(depth_mm: f64, rect: Option<[f64; 4]>, texture: Texture) -> Object {
    Object::Plane(PlaneObject {
        depth_mm,
        rect,
        texture,
    })
}

fn constant(c: Rgb) -> Texture {
    Texture::constant(c)
}

fn render_plain(scene: &Scene, display: &Display) -> LightField {
    render::render(
        scene,
        display,
        ReferencePlane::Middle,
        &TextureImages::new(),
    )
    .unwrap()
}

/// Pixel `(i, j)` of view `(ix, iy)`.
fn px(lf: &LightField, ix: usize, iy: usize, i: usize, j: usize) -> [f32; 3] {
    let o = 3 * (j * lf.width + i);
    let v = lf.view(ix, iy);
    [v[o], v[o + 1], v[o + 2]]
}

/// A deterministic texture image with detail at every pixel.
fn busy_image(w: usize, h: usize) -> TextureImage {
    let rgb = (0..w * h)
        .flat_map(|p| {
            let (x, y) = ((p % w) as f32, (p / w) as f32);
            let checker = if (p % w / 2 + p / w / 2).is_multiple_of(2) {
                1.0
            } else {
                0.2
            };
            [
                checker + 0.01 * x,
                0.5 + 0.4 * (0.7 * x + 1.3 * y).sin(),
                0.05 * y,
            ]
        })
        .collect();
    TextureImage::new(w, h, rgb).unwrap()
}

/// A plane at depth `z_k - z_ref` moves exactly as layer `k` does: every
/// view is the centre view (the texture itself, unshifted) sampled by the
/// decomposition's own 1-D interpolation at layer `k`'s shift relative to
/// the reference plane, `s_k(theta) - s_ref(theta)`.
#[test]
fn a_plane_at_a_layer_depth_moves_as_the_layer() {
    let d = paper_lf5();
    let (w, h) = (37, 23);
    let img = busy_image(w, h);
    let mut textures = TextureImages::new();
    textures.insert("busy.exr", img.clone());
    let n = d.views_per_axis;
    let a = view_angles_deg(n, d.fov_deg);
    let z_ref = ReferencePlane::Middle.depth_mm(&d);
    assert_eq!(z_ref, 6.25);
    let mut largest_shift = 0.0f64;
    for layer in &d.layers {
        let depth = layer.depth_mm - z_ref;
        let tex = Texture::Image(ImageTexture {
            path: "busy.exr".into(),
            gain: 1.0,
        });
        let s = scene(w, h, Aperture::PINHOLE, vec![plane(depth, None, tex)]);
        let lf = render::render(&s, &d, ReferencePlane::Middle, &textures).unwrap();
        let c = n / 2;
        assert_eq!(
            lf.view(c, c),
            &img.rgb[..],
            "the centre view is the texture"
        );
        let shift = |t: f64| {
            shift_px(layer.depth_mm, t, d.spacer_index, d.pitch_mm)
                - shift_px(z_ref, t, d.spacer_index, d.pitch_mm)
        };
        for iy in 0..n {
            for ix in 0..n {
                largest_shift = largest_shift.max(shift(a[ix]).abs());
                let xi = Interp1::new(w, shift(a[ix]));
                let yi = Interp1::new(h, shift(a[iy]));
                for j in 0..h {
                    let (y0, y1, wy0, wy1) = yi.taps[j];
                    for i in 0..w {
                        let (x0, x1, wx0, wx1) = xi.taps[i];
                        let got = px(&lf, ix, iy, i, j);
                        for (ch, &g) in got.iter().enumerate() {
                            let t = |x: usize, y: usize| img.rgb[3 * (y * w + x) + ch] as f64;
                            let want = wy0 * (wx0 * t(x0, y0) + wx1 * t(x1, y0))
                                + wy1 * (wx0 * t(x0, y1) + wx1 * t(x1, y1));
                            assert!(
                                (g as f64 - want).abs() < 2e-6,
                                "layer at {} mm, view ({ix}, {iy}), pixel ({i}, {j}): {g} vs {want}",
                                layer.depth_mm
                            );
                        }
                    }
                }
            }
        }
    }
    // The rear and front layers move by more than two pixels at the
    // cone's edge: a shift of the wrong sign or size shows.
    assert!(largest_shift > 2.0, "{largest_shift}");
}

/// A checker plane renders in view `(ix, iy)` as the pattern evaluated
/// directly at the pixel centres shifted by `s(d, theta)` (pinhole): the
/// centre view moved by `s(d, theta_ix) - s(d, theta_centre)` px.
#[test]
fn a_checker_plane_shows_the_exact_disparity() {
    let d = wide();
    let (w, h) = (48, 40);
    let n = d.views_per_axis;
    let a = view_angles_deg(n, d.fov_deg);
    let (white, grey) = ([1.0, 0.9, 0.8], [0.1, 0.2, 0.3]);
    for depth in [7.3, -4.1] {
        let tex = Texture::Checker(Checker {
            period_px: 6.0,
            colours: [white, grey],
            gain: 2.0,
        });
        let lf = render_plain(
            &scene(w, h, Aperture::PINHOLE, vec![plane(depth, None, tex)]),
            &d,
        );
        let s = |t: f64| shift_px(depth, t, d.spacer_index, d.pitch_mm);
        // The centre view is on the grid (odd n) and unshifted.
        assert_eq!(s(a[n / 2]), 0.0);
        for iy in 0..n {
            for ix in 0..n {
                for j in 0..h {
                    for i in 0..w {
                        let x = i as f64 + 0.5 - s(a[ix]);
                        let y = j as f64 + 0.5 - s(a[iy]);
                        let odd = ((x / 3.0).floor() as i64 + (y / 3.0).floor() as i64)
                            .rem_euclid(2)
                            == 1;
                        let c = if odd { grey } else { white };
                        let want = c.map(|v| (2.0 * v) as f32);
                        assert_eq!(
                            px(&lf, ix, iy, i, j),
                            want,
                            "{depth} mm ({ix}, {iy}) ({i}, {j})"
                        );
                    }
                }
            }
        }
        // The corner view moves by several pixels, so the test bites.
        assert!(s(a[n - 1]).abs() > 3.0);
        assert_ne!(lf.view(0, 0), lf.view(n / 2, n / 2));
    }
}

/// Content on the reference plane is at the same pixel in every view,
/// through the finite aperture too: bit for bit. Off it, it is not.
#[test]
fn a_plane_at_the_reference_depth_is_the_same_in_every_view() {
    let d = paper_lf5();
    let noise = Texture::Noise(Noise {
        seed: 3,
        cell_px: 2.5,
        octaves: 3,
        colours: [[0.0; 3], [4.0, 2.0, 1.0]],
        gain: 1.0,
    });
    let aperture = Aperture {
        extent_views: 2.0,
        samples: 4,
    };
    let lf = render_plain(
        &scene(30, 20, aperture, vec![plane(0.0, None, noise.clone())]),
        &d,
    );
    let c = lf.view(3, 3).to_vec();
    assert!(lf.views.iter().all(|v| *v == c));
    let off = render_plain(&scene(30, 20, aperture, vec![plane(3.0, None, noise)]), &d);
    assert_ne!(off.view(0, 3), off.view(6, 3));
}

/// A near card in front of an unbounded far plane: at every pixel of
/// every view the one seen is the one the ray meets first, found from the
/// ray geometry; at some pixel the answer changes between views, and the
/// order of the objects in the scene does not matter.
#[test]
fn the_nearer_plane_hides_the_farther_by_the_ray_geometry() {
    let d = wide();
    let (w, h) = (50, 6);
    let n = d.views_per_axis;
    let a = view_angles_deg(n, d.fov_deg);
    let (red, blue) = ([1.0, 0.0, 0.0], [0.0, 0.0, 1.0]);
    let (near, far) = (-6.0, 8.0);
    let objects = vec![
        plane(far, None, constant(blue)),
        plane(near, Some([20.0, -100.0, 30.0, 100.0]), constant(red)),
    ];
    let lf = render_plain(&scene(w, h, Aperture::PINHOLE, objects.clone()), &d);
    let reversed = objects.into_iter().rev().collect();
    assert_eq!(
        lf,
        render_plain(&scene(w, h, Aperture::PINHOLE, reversed), &d)
    );
    for iy in 0..n {
        for (ix, &theta) in a.iter().enumerate() {
            for i in 0..w {
                let x = i as f64 + 0.5 - shift_px(near, theta, d.spacer_index, d.pitch_mm);
                let want = if (20.0..30.0).contains(&x) { red } else { blue };
                for j in 0..h {
                    assert_eq!(px(&lf, ix, iy, i, j), want.map(|v| v as f32));
                }
            }
        }
    }
    // Pixel 18 is left of the card on the reference plane; the card, in
    // front of it, moves right in the views of an eye moved right.
    let red32 = red.map(|v| v as f32);
    assert_ne!(px(&lf, 0, 3, 18, 2), red32);
    assert_ne!(px(&lf, 3, 3, 18, 2), red32);
    assert_eq!(px(&lf, 6, 3, 18, 2), red32);
}

/// A box in front of the reference plane shows only its front in the
/// centre view; in a view of an eye moved right (`+theta_x`) its right
/// side appears right of the front face, as wide as the thickness's
/// shift, and the left side in the view from the left; likewise top and
/// bottom for `theta_y`.
#[test]
fn box_sides_show_in_oblique_views_on_the_eye_side() {
    let d = wide();
    let (w, h) = (80, 60);
    let n = d.views_per_axis;
    let (c, last) = (n / 2, n - 1);
    let a = view_angles_deg(n, d.fov_deg);
    let (front, side, back) = ([1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]);
    let (d0, thick) = (-4.0, 6.0);
    let [x0, y0, x1, y1] = [30.0, 20.0, 50.0, 40.0];
    let objects = vec![
        plane(10.0, None, constant(back)),
        Object::Box(BoxObject {
            depth_mm: d0,
            thickness_mm: thick,
            rect: Some([x0, y0, x1, y1]),
            texture: constant(front),
            side: Some(constant(side)),
        }),
    ];
    let lf = render_plain(&scene(w, h, Aperture::PINHOLE, objects), &d);
    let f32s = |c: Rgb| c.map(|v| v as f32);
    let sides = |ix: usize, iy: usize| -> Vec<(usize, usize)> {
        let mut out = Vec::new();
        for j in 0..h {
            for i in 0..w {
                if px(&lf, ix, iy, i, j) == f32s(side) {
                    out.push((i, j));
                }
            }
        }
        out
    };
    // Centre view: the front face exactly on its rectangle, no side.
    assert!(sides(c, c).is_empty());
    for j in 0..h {
        for i in 0..w {
            let inside = (30..50).contains(&i) && (20..40).contains(&j);
            let want = if inside { front } else { back };
            assert_eq!(px(&lf, c, c, i, j), f32s(want));
        }
    }
    let s = |depth: f64, t: f64| shift_px(depth, t, d.spacer_index, d.pitch_mm);
    let width = (s(d0 + thick, a[last]) - s(d0, a[last])).abs();
    assert!(width > 8.0, "{width}");
    // Eye moved right: the right side, right of the front face's image.
    let right = sides(last, c);
    let edge = x1 + s(d0, a[last]);
    assert!(!right.is_empty());
    assert!(right.iter().all(|&(i, _)| i as f64 + 0.5 >= edge));
    assert!(right
        .iter()
        .all(|&(_, j)| (y0..y1).contains(&(j as f64 + 0.5))));
    let per_row = right.len() as f64 / (y1 - y0);
    assert!((per_row - width).abs() <= 1.0, "{per_row} vs {width}");
    // Eye moved left: the left side, left of it.
    let left = sides(0, c);
    let edge = x0 + s(d0, a[0]);
    assert!(!left.is_empty() && left.iter().all(|&(i, _)| (i as f64 + 0.5) < edge));
    // Eye moved down (+theta_y): the bottom side, below; up: the top.
    let bottom = sides(c, last);
    let edge = y1 + s(d0, a[last]);
    assert!(!bottom.is_empty() && bottom.iter().all(|&(_, j)| j as f64 + 0.5 >= edge));
    let top = sides(c, 0);
    let edge = y0 + s(d0, a[0]);
    assert!(!top.is_empty() && top.iter().all(|&(_, j)| (j as f64 + 0.5) < edge));
    // A corner view shows two sides at once.
    let both = sides(last, last);
    assert!(both
        .iter()
        .any(|&(i, _)| i as f64 + 0.5 >= x1 + s(d0, a[last])));
    assert!(both
        .iter()
        .any(|&(_, j)| j as f64 + 0.5 >= y1 + s(d0, a[last])));
}

/// A side face's texture runs along its edge (`u`, left to right and top
/// to bottom) and back from the front face (`v`, the thickness in pixels
/// of the pitch); without one, the sides take the front's texture.
#[test]
fn box_side_textures_run_along_the_edge_and_back_from_the_front() {
    let d = wide();
    let (w, h) = (80, 60);
    let n = d.views_per_axis;
    let (c, last) = (n / 2, n - 1);
    let (c0, c1, back) = ([1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]);
    let (d0, thick) = (-4.0, 6.0);
    let rect = [30.0, 20.0, 50.0, 40.0];
    let boxed = |side: Option<Texture>| {
        let objects = vec![
            plane(10.0, None, constant(back)),
            Object::Box(BoxObject {
                depth_mm: d0,
                thickness_mm: thick,
                rect: Some(rect),
                texture: constant([1.0; 3]),
                side,
            }),
        ];
        render_plain(&scene(w, h, Aperture::PINHOLE, objects), &d)
    };
    let stripes = |period_px, orientation| {
        Some(Texture::Stripes(Stripes {
            period_px,
            orientation,
            colours: [c0, c1],
            gain: 1.0,
        }))
    };
    let colour_at = |lf: &LightField, ix, iy, i, j| {
        let p = px(lf, ix, iy, i, j);
        [c0, c1, back, [1.0; 3]]
            .iter()
            .position(|c| c.map(|v| v as f32) == p)
            .unwrap_or(9)
    };
    // Back from the front: one period over the thickness, so the front
    // half of the right side (left in the view) is c0, the back half c1.
    let lf = boxed(stripes(thick / d.pitch_mm, StripeOrientation::Horizontal));
    for j in 20..40 {
        let row: Vec<usize> = (0..w).map(|i| colour_at(&lf, last, c, i, j)).collect();
        let first_c1 = row.iter().position(|&k| k == 1).unwrap();
        let last_c0 = row.iter().rposition(|&k| k == 0).unwrap();
        assert!(last_c0 < first_c1, "{row:?}");
        let (n0, n1) = (
            row.iter().filter(|&&k| k == 0).count(),
            row.iter().filter(|&&k| k == 1).count(),
        );
        assert!(n0.abs_diff(n1) <= 1, "{row:?}");
    }
    // Along the edge: bars of 10 px from the face's corner, down the
    // right side (rows 20..30 c0, 30..40 c1) and across the bottom
    // (columns 30..40 c0, 40..50 c1).
    let lf = boxed(stripes(20.0, StripeOrientation::Vertical));
    for j in 20..40 {
        let want = if j < 30 { 0 } else { 1 };
        let row: Vec<usize> = (0..w).map(|i| colour_at(&lf, last, c, i, j)).collect();
        assert!(
            row.contains(&want) && !row.contains(&(1 - want)),
            "{j}: {row:?}"
        );
    }
    for i in 30..50 {
        let want = if i < 40 { 0 } else { 1 };
        let col: Vec<usize> = (0..h).map(|j| colour_at(&lf, c, last, i, j)).collect();
        assert!(
            col.contains(&want) && !col.contains(&(1 - want)),
            "{i}: {col:?}"
        );
    }
    // No side texture: the front's, so only the front's colour and the
    // back plane's are seen.
    let lf = boxed(None);
    for j in 0..h {
        for i in 0..w {
            assert!(colour_at(&lf, last, last, i, j) >= 2);
        }
    }
}

/// The partial pixels of row 0 of the centre view: values strictly
/// between the two sides of an edge.
fn partial_pixels(lf: &LightField) -> Vec<f32> {
    let c = lf.views_per_axis / 2;
    (0..lf.width)
        .map(|i| px(lf, c, c, i, 0)[0])
        .filter(|&v| v > 0.0 && v < 1.0)
        .collect()
}

/// A white half-plane on black: a pinhole keeps its edge a step at any
/// depth; a finite aperture spreads it over about `|s(d, theta_1) -
/// s(d, theta_0)|` px times the aperture's extent, growing with `|d|`,
/// and leaves an edge on the reference plane sharp.
#[test]
fn the_aperture_blurs_in_proportion_to_depth() {
    let d = wide();
    let edge = |depth: f64, aperture: Aperture| {
        let obj = plane(
            depth,
            Some([40.0, -1000.0, 1000.0, 1000.0]),
            constant([1.0; 3]),
        );
        render_plain(&scene(80, 1, aperture, vec![obj]), &d)
    };
    for depth in [-12.0, 0.0, 6.0, 12.0] {
        assert!(partial_pixels(&edge(depth, Aperture::PINHOLE)).is_empty());
    }
    let wide_aperture = |extent_views| Aperture {
        extent_views,
        samples: 16,
    };
    assert!(partial_pixels(&edge(0.0, wide_aperture(1.0))).is_empty());
    assert!(partial_pixels(&edge(0.0, wide_aperture(3.0))).is_empty());
    let mut widths = Vec::new();
    for (depth, extent) in [(6.0, 1.0), (12.0, 1.0), (-12.0, 1.0), (6.0, 2.0)] {
        let lf = edge(depth, wide_aperture(extent));
        let spread = disparity_px_per_view(depth, &d).unwrap().abs() * extent;
        let partial = partial_pixels(&lf);
        assert!(
            (partial.len() as f64 - spread).abs() <= 1.5,
            "{depth} mm, extent {extent}: {} partial pixels, expected about {spread}",
            partial.len()
        );
        // A ramp: rising monotonically across the edge.
        assert!(partial.windows(2).all(|p| p[0] <= p[1]), "{partial:?}");
        widths.push(partial.len());
    }
    // Twice the depth, or twice the aperture: about twice the blur.
    assert!(widths[1] >= 2 * widths[0] - 2 && widths[1] <= 2 * widths[0] + 2);
    assert!(widths[3] >= 2 * widths[0] - 2 && widths[3] <= 2 * widths[0] + 2);
    assert!(widths[1].abs_diff(widths[2]) <= 1);
}

/// The same light field bit for bit on 1, 2 and 3 threads.
#[test]
fn rendering_does_not_depend_on_the_thread_count() {
    let d = paper_lf5();
    let s = scene(
        41,
        29,
        Aperture {
            extent_views: 1.5,
            samples: 3,
        },
        vec![
            plane(
                6.0,
                None,
                Texture::Noise(Noise {
                    seed: 9,
                    cell_px: 3.0,
                    octaves: 4,
                    colours: [[0.1, 0.2, 0.3], [3.0, 2.0, 1.0]],
                    gain: 1.5,
                }),
            ),
            Object::Box(BoxObject {
                depth_mm: -5.0,
                thickness_mm: 3.0,
                rect: Some([10.0, 8.0, 30.0, 20.0]),
                texture: Texture::Stripes(Stripes {
                    period_px: 3.0,
                    orientation: StripeOrientation::Horizontal,
                    colours: [[1.0; 3], [0.0; 3]],
                    gain: 1.0,
                }),
                side: None,
            }),
        ],
    );
    let on = |threads: usize| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap()
            .install(|| render_plain(&s, &d))
    };
    let bits =
        |lf: &LightField| -> Vec<u32> { lf.views.iter().flatten().map(|v| v.to_bits()).collect() };
    let one = bits(&on(1));
    assert_eq!(one, bits(&on(2)));
    assert_eq!(one, bits(&on(3)));
}

const SIZE: &str = "version = 1\nwidth = 16\nheight = 12\n";

/// Every broken scene is one line naming the scene file and the field,
/// and nothing is written.
#[test]
fn bad_scenes_are_refused_with_the_file_named_and_nothing_written() {
    let dir = tempfile::tempdir().unwrap();
    let cases = [
        ("unknown-field", format!("{SIZE}colour = [1, 1, 1]\n"), "unknown field `colour`"),
        (
            "negative-size",
            "version = 1\nwidth = -16\nheight = 12\n".to_string(),
            "`width`",
        ),
        (
            "zero-size",
            "version = 1\nwidth = 16\nheight = 0\n".to_string(),
            "height must be from 1",
        ),
        (
            "missing-texture",
            format!(
                "{SIZE}[[object]]\nkind = \"plane\"\ndepth_mm = 1\ntexture = {{ kind = \"image\", path = \"textures/absent.exr\" }}\n"
            ),
            "object[0].texture.path = \"textures/absent.exr\"",
        ),
        (
            "zero-samples",
            format!("{SIZE}[aperture]\nsamples = 0\n"),
            "aperture.samples",
        ),
        (
            "zero-period",
            format!(
                "{SIZE}[[object]]\nkind = \"plane\"\ndepth_mm = 1\ntexture = {{ kind = \"checker\", period_px = 0 }}\n"
            ),
            "object[0].texture.period_px must be > 0 px, got 0",
        ),
    ];
    for (name, text, needle) in cases {
        let file = dir.path().join(format!("{name}.toml"));
        std::fs::write(&file, text).unwrap();
        let out = dir.path().join(format!("out-{name}"));
        let cfg = RenderConfig {
            scene: file.clone(),
            output_dir: out.clone(),
            ..Default::default()
        };
        match render::run(&cfg, &mut |_, _| {}) {
            Err(e @ Error::BadInput { .. }) => {
                let msg = e.to_string();
                assert!(!msg.contains('\n'), "{msg}");
                assert!(msg.contains(&file.display().to_string()), "{msg}");
                assert!(msg.contains(needle), "{name}: {msg}");
                assert_eq!(e.exit_code(), 3);
            }
            other => panic!("{name}: {other:?}"),
        }
        assert!(!out.exists(), "{name}: the output folder was made");
    }
    let cfg = RenderConfig {
        scene: dir.path().join("absent.toml"),
        output_dir: dir.path().join("out-absent"),
        ..Default::default()
    };
    assert!(matches!(
        render::run(&cfg, &mut |_, _| {}),
        Err(Error::BadInput { .. })
    ));
}

/// `run` on real files: an EXR texture read and converted (linear Rec.709
/// to itself), every view `view-IX-IY.exr` as the in-memory render gives
/// it, the contact sheet, and `lightfield.json` with each object's depths
/// and disparity; the folder then needs `force`.
#[test]
fn run_writes_every_view_the_record_and_the_contact_sheet() {
    let dir = tempfile::tempdir().unwrap();
    let (tw, th) = (12, 8);
    let tex = busy_image(tw, th);
    let planes: Vec<(&str, Vec<f32>)> = ["R", "G", "B"]
        .iter()
        .enumerate()
        .map(|(c, n)| (*n, tex.rgb.iter().skip(c).step_by(3).copied().collect()))
        .collect();
    std::fs::create_dir(dir.path().join("textures")).unwrap();
    l3d_hdr::io::write::write_exr(
        &dir.path().join("textures/busy.exr"),
        tw,
        th,
        planes,
        l3d_hdr::io::write::ExrPrecision::Float,
        l3d_hdr::io::write::ExrCompression::None,
        None,
    )
    .unwrap();
    let text = format!(
        "{SIZE}background = [0.1, 0.1, 0.1]\n\
         [aperture]\nsamples = 2\n\
         [[object]]\nkind = \"plane\"\ndepth_mm = 3\nrect = [1, 1, 15, 11]\n\
         texture = {{ kind = \"image\", path = \"textures/busy.exr\", gain = 4 }}\n\
         [[object]]\nkind = \"box\"\ndepth_mm = -5\nthickness_mm = 2\nrect = [4, 3, 9, 8]\n\
         texture = {{ kind = \"checker\", period_px = 2 }}\n"
    );
    let file = dir.path().join("scene.toml");
    std::fs::write(&file, text).unwrap();
    let out = dir.path().join("out");
    let cfg = RenderConfig {
        scene: file.clone(),
        output_dir: out.clone(),
        float_views: true,
        ..Default::default()
    };
    let mut calls = 0;
    let outcome = render::run(&cfg, &mut |done, total| {
        calls += 1;
        assert_eq!((done, total), (calls, 49));
    })
    .unwrap();
    assert_eq!(calls, 49);
    let display = paper_lf5();
    let scene = Scene::read(&file).unwrap();
    let mut textures = TextureImages::new();
    textures.insert("textures/busy.exr", tex);
    let lf = render::render(&scene, &display, ReferencePlane::Middle, &textures).unwrap();
    for (ix, iy) in [(0, 0), (6, 0), (3, 3), (2, 5), (6, 6)] {
        let path = out.join(view_file_name(ix, iy, 7));
        let img = l3d_hdr::io::read_image(&path, &Default::default()).unwrap();
        assert_eq!((img.width, img.height), (16, 12));
        assert_eq!(img.rgb, lf.view(ix, iy), "{}", path.display());
        let chroma = img.info.declared_chromaticities.unwrap();
        assert!((chroma.red[0] - 0.64).abs() < 1e-6, "{chroma:?}");
    }
    let names: Vec<String> = (0..7)
        .flat_map(|iy| (0..7).map(move |ix| format!("view-{ix}-{iy}.exr")))
        .collect();
    for name in &names {
        assert!(out.join(name).is_file(), "{name}");
    }
    let sheet = image::open(out.join(render::CONTACT_SHEET_FILE)).unwrap();
    assert_eq!(
        (sheet.width(), sheet.height()),
        (7 * 16 + 6 * 2, 7 * 12 + 6 * 2)
    );
    assert!(!out.join(l3d_hdr::LOCK_FILE).exists());
    assert_eq!(
        outcome.files.last().unwrap(),
        &out.join(render::RECORD_FILE)
    );

    let record: LightFieldRecord =
        serde_json::from_str(&std::fs::read_to_string(out.join("lightfield.json")).unwrap())
            .unwrap();
    assert_eq!(record, outcome.record);
    assert_eq!(record.view_files, names);
    assert!(record.view_precisions.iter().all(|p| p == "float"));
    assert_eq!(record.display.name, "paper-lf-5");
    assert_eq!(record.display.views_per_axis, 7);
    assert_eq!(record.reference_depth_mm, 6.25);
    assert_eq!(record.aperture.samples_per_axis, 2);
    assert!((record.aperture.extent_deg - 10.0 / 6.0).abs() < 1e-12);
    assert_eq!(record.textures.len(), 1);
    assert_eq!(
        record.textures[0].input_colourspace,
        "Linear Rec.709 (sRGB)"
    );
    let [p, b] = &record.objects[..] else {
        panic!("{:?}", record.objects)
    };
    assert_eq!((p.kind.as_str(), b.kind.as_str()), ("plane", "box"));
    assert_eq!((p.depth_mm, p.depth_from_front_mm), (3.0, 9.25));
    assert_eq!((b.depth_mm, b.depth_from_front_mm), (-5.0, 1.25));
    assert_eq!(b.back_depth_from_front_mm, Some(3.25));
    let a = view_angles_deg(7, 10.0);
    let s = |d: f64, t: f64| shift_px(d, t, 1.49, 0.149);
    let want = s(3.0, a[4]) - s(3.0, a[3]);
    assert!((p.disparity_px_per_view.unwrap() - want).abs() < 1e-12);
    assert!(b.disparity_px_per_view.unwrap() < 0.0);
    assert!(p.back_depth_mm.is_none());

    // Written once: the folder now needs force.
    assert!(matches!(
        render::run(&cfg, &mut |_, _| {}),
        Err(Error::Output { .. })
    ));
    let again = RenderConfig { force: true, ..cfg };
    render::run(&again, &mut |_, _| {}).unwrap();
}

fn repo(path: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join(path)
}

/// The repository's sample scene renders on its default display: four
/// objects within the stack's depth, finite views with parallax between
/// the corners, half-float views, the contact sheet.
#[test]
fn the_sample_scene_renders() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = RenderConfig {
        scene: repo("samples/lightfield/scene.toml"),
        output_dir: dir.path().join("out"),
        ..Default::default()
    };
    let outcome = render::run(&cfg, &mut |_, _| {}).unwrap();
    let r = &outcome.record;
    assert_eq!((r.width, r.height), (160, 120));
    assert_eq!(r.objects.len(), 4);
    for o in &r.objects {
        assert!(
            o.depth_mm.abs() <= 6.25 && o.depth_from_front_mm >= 0.0,
            "{o:?}"
        );
        if let Some(back) = o.back_depth_from_front_mm {
            assert!(back <= 12.5, "{o:?}");
        }
    }
    assert_eq!(r.textures[0].width, 1024);
    assert!(r.view_precisions.iter().all(|p| p == "half"));
    assert!(dir
        .path()
        .join("out")
        .join(render::CONTACT_SHEET_FILE)
        .is_file());
    let corner = |name: &str| {
        l3d_hdr::io::read_image(&dir.path().join("out").join(name), &Default::default())
            .unwrap()
            .rgb
    };
    let (a, b) = (corner("view-0-0.exr"), corner("view-6-6.exr"));
    assert!(a.iter().chain(&b).all(|v| v.is_finite() && *v >= 0.0));
    assert_ne!(a, b);
    // HDR: the box's front is 8x its stripes' colour.
    assert!(a.iter().fold(0.0f32, |m, &v| m.max(v)) > 4.0);
}
