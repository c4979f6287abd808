"""Renderer: analytic depth, distortion, photometric consistency between views, anti-aliasing."""

import cv2
import numpy as np
import pytest

from eventvo.events import Calibration
from eventvo.kernels import sim as sim_kernels
from eventvo.sim.render import RayBundle, RayTiles, Renderer, undistort_pixels
from eventvo.sim.scene import Illumination, SceneBuilder, SceneConfig, generate_scene
from eventvo.sim.textures import PHOTOS, TextureAtlas, checkers_texture, mip_pyramid, photo_texture
from eventvo.sim.trajectories import sample_trajectory
from eventvo.rigid import invert_matrix

from sim_fixtures import plane_scene


def test_fronto_parallel_plane_depth_is_constant(small_calib):
    frame = Renderer(plane_scene(distance=2.5), small_calib).render(np.eye(4))
    assert np.allclose(frame.depth, 2.5, atol=1e-5)
    assert (frame.surface == 0).all()
    assert np.isfinite(frame.log_intensity).all()


def test_tilted_plane_depth_matches_the_analytic_intersection(small_calib):
    scene = plane_scene(distance=3.0)
    # Turn the camera 20 degrees about its y axis: the wall is now seen at an angle.
    a = np.deg2rad(20)
    pose = np.eye(4)
    pose[:3, :3] = [[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]]
    depth = Renderer(scene, small_calib).render(pose).depth
    c = small_calib
    yy, xx = np.mgrid[0 : c.height, 0 : c.width]
    rays = np.stack([(xx - c.cx) / c.fx, (yy - c.cy) / c.fy, np.ones_like(xx, float)], -1)
    # World plane z = 3: a camera ray r (camera frame) reaches it at s with (R r)_z s = 3; z-depth is s.
    expected = 3.0 / (rays @ pose[:3, :3].T)[..., 2]
    assert np.allclose(depth, expected, rtol=1e-5)


def test_nothing_hit_gives_sky_and_infinite_depth(small_calib):
    pose = np.eye(4)
    pose[:3, :3] = np.diag([1.0, -1.0, -1.0])  # looking away from the wall
    frame = Renderer(plane_scene(), small_calib).render(pose)
    assert np.isinf(frame.depth).all() and (frame.surface == -1).all()
    assert np.allclose(frame.log_intensity, np.log(0.5 + 1e-3))


@pytest.mark.parametrize("model,coeffs", [("radtan", (-0.3, 0.1, 0.001, -0.002, 0.0)),
                                          ("equidistant", (-0.02, 0.01, -0.005, 0.001))])
def test_undistorted_rays_project_back_to_their_pixels(model, coeffs):
    c = Calibration(64, 48, 50.0, 51.0, 31.0, 24.0, model, coeffs)
    yy, xx = np.mgrid[0:48, 0:64].astype(np.float64)
    xy = undistort_pixels(c, xx.ravel(), yy.ravel())
    pts = np.concatenate([xy, np.ones((len(xy), 1))], 1).reshape(-1, 1, 3)
    if model == "equidistant":
        back, _ = cv2.fisheye.projectPoints(pts, np.zeros(3), np.zeros(3), c.K, np.array(coeffs))
    else:
        back, _ = cv2.projectPoints(pts, np.zeros(3), np.zeros(3), c.K, np.array(coeffs))
    assert np.abs(back.reshape(-1, 2) - np.stack([xx.ravel(), yy.ravel()], 1)).max() < 1e-6


def test_distorted_camera_sees_the_plane_at_the_same_depth():
    c = Calibration(64, 48, 50.0, 50.0, 31.5, 23.5, "radtan", (-0.3, 0.1, 0.0, 0.0))
    frame = Renderer(plane_scene(distance=2.0), c).render(np.eye(4))
    assert np.allclose(frame.depth, 2.0, atol=1e-5)


def test_tiled_culling_equals_testing_every_rectangle(room_scene, small_calib):
    renderer = Renderer(room_scene, small_calib)
    c = 0.5 * (room_scene.free_min + room_scene.free_max)
    pose = np.eye(4)
    pose[:3, :3] = [[0, 0, 1], [-1, 0, 0], [0, -1, 0]]
    pose[:3, 3] = c
    _, geometry = renderer._in_camera(pose)
    rays = renderer.rays.center
    tiles = renderer.rays.center_tiles
    tiled = sim_kernels.cast_rays(rays, tiles.order, tiles.start, tiles.bounds, *geometry)
    one = RayTiles(np.arange(len(rays)), np.array([0, len(rays)]), np.array([[-np.inf, np.inf, -np.inf, np.inf]]))
    brute = sim_kernels.cast_rays(rays, one.order, one.start, one.bounds, *geometry)
    for a, b in zip(tiled, brute):
        assert np.array_equal(a, b)
    assert (tiled[0] >= 0).all()  # a closed room: every ray hits a wall


def test_projected_bounds_contain_the_visible_part_tightly():
    """Bounds of rectangles (some straddling the camera plane) against dense samples of them."""
    rng = np.random.default_rng(4)
    n = 40
    origin = rng.uniform(-3, 3, (n, 3))
    u = rng.normal(size=(n, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    v = np.cross(u, rng.normal(size=(n, 3)))
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    size = rng.uniform(0.5, 4, (n, 2))
    bounds = sim_kernels.rect_bounds(origin, u, v, size)
    g = np.linspace(0, 1, 201)
    ga, gb = np.meshgrid(g, g)
    for r in range(n):
        pts = origin[r] + (ga.ravel()[:, None] * size[r, 0]) * u[r] + (gb.ravel()[:, None] * size[r, 1]) * v[r]
        pts = pts[pts[:, 2] >= sim_kernels.NEAR]
        if not len(pts):
            assert bounds[r, 0] > bounds[r, 1]
            continue
        x, y = pts[:, 0] / pts[:, 2], pts[:, 1] / pts[:, 2]
        lo = np.array([x.min(), y.min()])
        hi = np.array([x.max(), y.max()])
        assert np.all(bounds[r, [0, 2]] <= lo + 1e-9) and np.all(bounds[r, [1, 3]] >= hi - 1e-9)
        if (pts[:, 2] > 0.5).all():  # entirely in front: the box is the samples' box
            span = hi - lo
            assert np.all(lo - bounds[r, [0, 2]] < 0.02 * span) and np.all(bounds[r, [1, 3]] - hi < 0.02 * span)


def test_box_faces_point_outwards_and_room_faces_inwards():
    atlas = TextureAtlas.from_images([np.zeros((32, 32), np.float32)], ["flat"])
    b = SceneBuilder(atlas, np.random.default_rng(0))
    b.box((1.0, 2.0, 3.0), (0.5, 0.7, 0.9), 0.4)
    b.box((0.0, 0.0, 0.0), (4.0, 4.0, 2.0), 0.0, inward=True)
    s = b.build(0.5, (0, 0, 0), (1, 1, 1), "room", (8, 8, 4))
    centres = s.origin + 0.5 * (s.size[:, :1] * s.axis_u + s.size[:, 1:] * s.axis_v)
    out = np.einsum("ij,ij->i", centres[:6] - [1.0, 2.0, 3.0], s.normal[:6])
    inw = np.einsum("ij,ij->i", centres[6:], s.normal[6:])
    assert (out > 0).all() and (inw < 0).all()
    assert np.allclose(np.sort(s.size[:6].prod(1)), np.sort(np.repeat([1.0 * 1.4, 1.4 * 1.8, 1.0 * 1.8], 2)))


def test_views_are_photometrically_consistent_through_depth_and_poses(room_scene):
    """Reproject view 1 into view 2 with view 1's depth and the two poses: the intensities agree."""
    calib = Calibration(120, 90, 96.0, 96.0, 59.5, 44.5)
    traj = sample_trajectory("fast_handheld", room_scene, calib, 1.0, np.random.default_rng(0))
    renderer = Renderer(room_scene, calib)
    m1, m2 = traj.matrices(np.array([100_000, 150_000]))

    f1, f2 = renderer.render(m1), renderer.render(m2)

    def errors(pose2):
        yy, xx = np.mgrid[0:90, 0:120].astype(np.float64)
        d = f1.depth.astype(np.float64)
        pts = np.stack([(xx - calib.cx) / calib.fx * d, (yy - calib.cy) / calib.fy * d, d, np.ones_like(d)], -1)
        q = pts @ (invert_matrix(pose2) @ m1).T
        u = (calib.fx * q[..., 0] / q[..., 2] + calib.cx).astype(np.float32)
        v = (calib.fy * q[..., 1] / q[..., 2] + calib.cy).astype(np.float32)
        l2 = cv2.remap(f2.log_intensity, u, v, cv2.INTER_LINEAR)
        d2 = cv2.remap(f2.depth, u, v, cv2.INTER_NEAREST)
        s = f1.surface
        edge = np.zeros(s.shape, bool)
        for dy in (-1, 0, 1):
            for dx in (-1, 0, 1):
                edge |= np.roll(np.roll(s, dy, 0), dx, 1) != s
        ok = (u > 1) & (u < 118) & (v > 1) & (v < 88) & ~edge & (np.abs(d2 - q[..., 2]) < 0.01 * q[..., 2])
        return np.abs(l2 - f1.log_intensity)[ok], ok.mean(), np.hypot(u - xx, v - yy)[ok]

    err, coverage, flow = errors(m2)
    assert coverage > 0.5 and np.median(flow) > 3  # a real motion, mostly visible in both views
    assert np.median(err) < 0.03 and np.percentile(err, 95) < 0.15
    # The check can fail: reprojecting with a slightly wrong pose breaks the correspondence.
    wrong = m2.copy()
    wrong[:3, 3] += [0.1, 0.0, 0.0]
    assert np.median(errors(wrong)[0]) > 3 * np.median(err)


def test_mip_mapping_matches_a_supersampled_reference():
    """A fine checkerboard seen at an angle aliases without filtering; mip-mapping comes close to
    the 8x8 supersampled image (a little blurrier: the footprint is isotropic)."""
    tex = checkers_texture(np.random.default_rng(2), 256)
    scene = plane_scene(distance=2.0, texture=tex, tile_m=0.5)
    calib = Calibration(48, 32, 40.0, 40.0, 23.5, 15.5)
    pose = np.eye(4)
    a = np.deg2rad(40)
    pose[:3, :3] = [[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]]
    mip = np.exp(Renderer(scene, calib).render(pose).log_intensity)
    ref = np.exp(Renderer(scene, calib, supersample=8).render(pose).log_intensity)
    point = scene_point_sampled(scene, calib, pose)
    err_mip = np.abs(mip - ref).mean()
    err_point = np.abs(point - ref).mean()
    assert err_mip < 0.1 and abs(mip.mean() - ref.mean()) < 0.02
    assert err_point > 2.5 * err_mip


def scene_point_sampled(scene, calib, pose):
    """The same view with level-0 texture lookups only (an atlas without coarser levels)."""
    level0 = scene.atlas.level(0, 0)
    flat = TextureAtlas(level0.ravel().copy(), np.array([0, level0.size]), level0.shape[0], ("level 0",))
    only = type(scene)(**{**{k: getattr(scene, k) for k in scene.__dataclass_fields__}, "atlas": flat})
    return np.exp(Renderer(only, calib).render(pose).log_intensity)


def test_mip_pyramid_levels_are_box_averages():
    img = np.random.default_rng(0).uniform(size=(16, 16)).astype(np.float32)
    levels = mip_pyramid(img)
    assert [lv.shape[0] for lv in levels] == [16, 8, 4, 2, 1]
    assert levels[1][2, 3] == pytest.approx(img[4:6, 6:8].mean())
    assert levels[-1][0, 0] == pytest.approx(img.mean(), rel=1e-5)


def test_bundled_photographs_load_without_network():
    for name in PHOTOS:
        tex = photo_texture(name, 64)
        assert tex.shape == (64, 64) and tex.min() >= 0 and tex.max() <= 1 and tex.std() > 0.05


@pytest.mark.parametrize("kind", ["room", "corridor", "open"])
def test_scene_generation_is_deterministic_and_keeps_obstacles_out_of_the_free_box(kind):
    a = generate_scene(SceneConfig(kind=kind, num_photos=2, num_procedural=2), np.random.default_rng(5))
    b = generate_scene(SceneConfig(kind=kind, num_photos=2, num_procedural=2), np.random.default_rng(5))
    assert np.array_equal(a.origin, b.origin) and np.array_equal(a.atlas.data, b.atlas.data)
    assert a.kind == kind
    # Sample every rectangle densely: no surface point lies inside the free box.
    g = np.linspace(0, 1, 9)
    ga, gb = np.meshgrid(g, g)
    pts = (a.origin[:, None] + (ga.ravel()[None, :, None] * a.size[:, None, :1]) * a.axis_u[:, None]
           + (gb.ravel()[None, :, None] * a.size[:, None, 1:]) * a.axis_v[:, None]).reshape(-1, 3)
    inside = np.all((pts > a.free_min) & (pts < a.free_max), axis=1)
    assert not inside.any()


def test_ray_bundle_differentials_are_one_pixel_apart(small_calib):
    rays = RayBundle.from_calibration(small_calib, supersample=2)
    assert rays.sub.shape == (64 * 48 * 4, 3)
    assert np.allclose(rays.dx[:, 0], 0.5 / small_calib.fx) and np.allclose(rays.dy[:, 1], 0.5 / small_calib.fy)


def test_illumination_gains():
    t = np.linspace(0, 2e6, 2001)
    dim = np.array([Illumination("dimming", 1.0, 0.5).gain(x) for x in t])
    assert dim.max() <= 1 + 1e-12 and dim.min() == pytest.approx(np.exp(-1.0), rel=1e-3)
    sweep = np.array([Illumination("hdr_sweep", np.log(100.0), duration_s=2.0).gain(x) for x in t])
    assert sweep[0] == pytest.approx(0.01) and sweep[-1] == pytest.approx(1.0) and np.all(np.diff(sweep) >= 0)
    flicker = np.array([Illumination("flicker", 0.2, 100.0).gain(x) for x in np.linspace(0, 20_000, 2001)])
    assert flicker.min() == pytest.approx(0.8, abs=1e-3) and flicker.max() == pytest.approx(1.2, abs=1e-3)
    with pytest.raises(ValueError):
        Illumination("flicker", 1.5)
    with pytest.raises(ValueError):
        Illumination("strobe")


def test_illumination_reaches_the_rendered_log_intensity(small_calib):
    scene = plane_scene().with_illumination(Illumination("hdr_sweep", np.log(10.0), duration_s=1.0))
    renderer = Renderer(scene, small_calib, log_eps=1e-9)
    dark, bright = renderer.render(np.eye(4), 0), renderer.render(np.eye(4), 1e6)
    assert np.allclose(bright.log_intensity - dark.log_intensity, np.log(10.0), atol=1e-4)


def test_supersampling_pools_sub_pixels_and_marks_edges(room_scene, small_calib):
    pose = np.eye(4)
    pose[:3, :3] = [[0, 0, 1], [-1, 0, 0], [0, -1, 0]]
    pose[:3, 3] = 0.5 * (room_scene.free_min + room_scene.free_max)
    one = Renderer(room_scene, small_calib).render(pose)
    four = Renderer(room_scene, small_calib, supersample=2).render(pose)
    assert np.array_equal(one.depth, four.depth)  # depth always from the pixel-centre rays
    edges = four.surface == -2
    assert 0 < edges.mean() < 0.2
    assert (four.surface[~edges] == one.surface[~edges]).mean() > 0.999
    assert np.median(np.abs(four.log_intensity - one.log_intensity)) < 0.05
