"""Renderer (curve_env/render.py) and video writer (curve_env/video.py), on synthetic snapshots."""

import sys

import numpy as np
import pytest

from curve_env.render import Renderer, Snapshot
from curve_env.video import write_video

ARENA = (2.0, 1.5)
RADIUS = 0.035


def circle(cx, cy, r, m=120):
    t = np.linspace(0.0, 2.0 * np.pi, m, endpoint=False)
    return np.c_[cx + r * np.cos(t), cy + r * np.sin(t)]


CURVES = [circle(1.0, 0.75, 0.5), circle(1.0, 0.75, 0.25)[::-1]]


def snapshot(t, position, assigned=None, slots=None, links=None):
    position = np.asarray(position, dtype=np.float64).reshape(-1, 2)
    n = len(position)
    return Snapshot(
        time=t,
        position=position,
        heading=np.zeros(n),
        assigned=np.full(n, -1, dtype=np.int64) if assigned is None else np.asarray(assigned),
        slots=np.arange(n, dtype=np.int64) if slots is None else np.asarray(slots),
        links=np.zeros((0, 3), dtype=np.int64) if links is None else np.asarray(links),
    )


def px(renderer, xy):
    """Pixel (row, col) of arena point xy, by the renderer's own transform."""
    col, row = renderer._to_px(np.asarray([xy], dtype=np.float64))[0]
    return int(row), int(col)


@pytest.fixture
def renderer():
    pytest.importorskip("pygame")
    r = Renderer(ARENA, CURVES, RADIUS, mode="rgb_array", width_px=400)
    yield r
    r.close()


def test_rgb_array_frame_shows_robots(renderer):
    empty = renderer.draw(snapshot(0.0, np.zeros((0, 2))))
    robots = [(0.3, 0.3), (1.0, 0.75)]  # both off the curves
    frame = renderer.draw(snapshot(0.1, robots, assigned=[-1, 0]))
    assert frame.dtype == np.uint8
    assert frame.shape == (renderer.height, renderer.width, 3)
    for xy in robots:
        row, col = px(renderer, (xy[0], xy[1] - 0.5 * RADIUS))  # off the heading line
        assert not np.array_equal(frame[row, col], empty[row, col])
    # admitted robot takes its curve's colour, the other is grey: different fills
    fills = [frame[px(renderer, (x, y - 0.5 * RADIUS))] for x, y in robots]
    assert not np.array_equal(fills[0], fills[1])


def test_no_robots(renderer):
    frame = renderer.draw(snapshot(0.0, np.zeros((0, 2))))
    assert frame.shape == (renderer.height, renderer.width, 3)
    assert frame.std() > 0  # arena and curves are drawn


def test_frames_are_independent_copies(renderer):
    a = renderer.draw(snapshot(0.0, [(0.3, 0.3)]))
    before = a.copy()
    renderer.draw(snapshot(0.1, [(1.7, 1.2)]))
    assert np.array_equal(a, before)


def test_close_twice(renderer):
    renderer.close()
    renderer.close()


def test_trail_follows_moving_robot(renderer):
    start = (0.2, 0.2)
    probe = px(renderer, (0.4, 0.2))  # passed through, far from the final position
    still = renderer.draw(snapshot(0.0, np.zeros((0, 2))))
    for k in range(40):
        frame = renderer.draw(snapshot(0.05 * k, [(start[0] + 0.012 * k, start[1])]))
    assert not np.array_equal(frame[probe], still[probe])
    # the trail is dropped once the slot leaves
    frame = renderer.draw(snapshot(2.1, np.zeros((0, 2))))
    assert np.array_equal(frame[probe], still[probe])


def test_links_drawn_between_robots(renderer):
    robots = [(0.3, 0.3), (0.3, 1.2)]
    probe = px(renderer, (0.3, 0.75))
    without = renderer.draw(snapshot(0.0, robots))
    with_link = renderer.draw(snapshot(0.0, robots, links=[[0, 1, 1]]))
    assert not np.array_equal(with_link[probe], without[probe])


def test_invalid_arguments():
    with pytest.raises(ValueError, match="mode"):
        Renderer(ARENA, CURVES, RADIUS, mode="ansi")
    with pytest.raises(ValueError, match="heading"):
        Snapshot(0.0, np.zeros((2, 2)), np.zeros(3), np.zeros(2, np.int64),
                 np.zeros(2, np.int64), np.zeros((0, 3), np.int64))


def test_missing_pygame_says_what_to_install(monkeypatch):
    monkeypatch.setitem(sys.modules, "pygame", None)
    with pytest.raises(ImportError, match=r"pip install 'curve_env\[render\]'"):
        Renderer(ARENA, CURVES, RADIUS, mode="rgb_array")


def frames(renderer, count):
    for k in range(count):
        yield renderer.draw(snapshot(0.05 * k, [(0.2 + 0.03 * k, 0.5)], assigned=[0]))


@pytest.mark.parametrize("suffix", [".gif", ".mp4"])
def test_write_video_round_trip(renderer, tmp_path, suffix):
    iio2 = pytest.importorskip("imageio.v2")
    path = write_video(frames(renderer, 12), tmp_path / f"episode{suffix}", fps=20)
    assert path.stat().st_size > 0
    reader = iio2.get_reader(path)
    try:
        read = [f for f in reader]
    finally:
        reader.close()
    assert len(read) == 12
    h, w = renderer.height, renderer.width
    if suffix == ".mp4":  # padded to even sizes for yuv420p
        h, w = h + h % 2, w + w % 2
    assert read[0].shape[:2] == (h, w)


def test_write_video_rejects_bad_input(tmp_path):
    pytest.importorskip("imageio")
    frame = np.zeros((10, 10, 3), dtype=np.uint8)
    with pytest.raises(ValueError, match="suffix|end in"):
        write_video([frame], tmp_path / "episode.avi")
    with pytest.raises(ValueError, match="at least one frame"):
        write_video([], tmp_path / "episode.gif")
    with pytest.raises(ValueError, match="uint8"):
        write_video([frame.astype(np.float32)], tmp_path / "episode.gif")


def test_memory_flat_over_many_frames(renderer):
    """Long episodes must not grow memory: the surfaces are reused."""
    statm = "/proc/self/statm"
    try:
        open(statm).close()
    except OSError:
        pytest.skip("needs /proc")

    def rss_mb():
        with open(statm) as f:
            return int(f.read().split()[1]) * 4096 / 2**20

    snaps = [snapshot(0.05 * k, [(0.2 + 0.001 * k, 0.5), (1.0, 1.0)], assigned=[0, -1],
                      links=[[0, 1, 3]]) for k in range(1000)]
    for s in snaps[:200]:
        renderer.draw(s)
    before = rss_mb()
    for s in snaps:
        renderer.draw(s)
    assert rss_mb() - before < 20.0


def test_refused_robots_have_their_own_fill(renderer):
    robots = [(0.3, 0.3), (1.7, 0.3)]
    snap = snapshot(0.0, robots)
    refused = Snapshot(time=0.0, position=snap.position, heading=snap.heading,
                       assigned=snap.assigned, slots=snap.slots, links=snap.links,
                       refused=np.array([False, True]))
    frame = renderer.draw(refused)
    fills = [frame[px(renderer, (x, y - 0.5 * RADIUS))] for x, y in robots]
    assert not np.array_equal(fills[0], fills[1])
    with pytest.raises(ValueError, match="refused"):
        Snapshot(time=0.0, position=snap.position, heading=snap.heading, assigned=snap.assigned,
                 slots=snap.slots, links=snap.links, refused=np.array([True]))
