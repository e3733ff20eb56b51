"""The camera's frame sources without ROS: the factory and the folder source."""
import cv2
import numpy as np
import pytest

from vision_ps import frame_sources as fs

pytestmark = pytest.mark.unit

PARAMS = dict(source="folder", device="0", folder="", encoder_csv="encoders.csv", fps=30.0, species="beech",
              exposure_s=1e-3, gain_db=0.0, bits=8, seed=0, lights=2, zenith_deg=80.0,
              azimuths_deg=[0.0, 180.0, 150.0], cutterhead_offset_mm=100.0, width_px=64, height_px=32, fov_mm=52.0,
              trigger_step_counts=0, max_frames=0)


def _folder(tmp_path):
    rng = np.random.default_rng(0)
    images = [rng.integers(0, 255, (32, 64), dtype=np.uint8), rng.integers(0, 4095, (32, 64), dtype=np.uint16)]
    for k, img in enumerate(images):
        assert cv2.imwrite(str(tmp_path / f"f{k}.png"), img)
    (tmp_path / "encoders.csv").write_text("file,encoder_count,light_index\nf0.png,100,0\nmissing.png,150,0\n"
                                           "f1.png,200,1\n")
    return images


def test_factory_picks_the_source_by_name(tmp_path):
    _folder(tmp_path)
    src = fs.make_frame_source({**PARAMS, "folder": str(tmp_path)})
    assert isinstance(src, fs.FolderFrameSource) and src.polled and src.stamp_by == "clock"
    sim = fs.make_frame_source({**PARAMS, "source": "sim"})
    assert isinstance(sim, fs.SimFrameSource) and sim.wants_ground_truth and sim.stamp_by == "trigger"
    assert list(sim.on_feed(0, 100.0, 0.01)) == list(sim.poll()) == []   # no ground truth yet: no frame
    with pytest.raises(ValueError, match=r"^parameter source = 'bogus': expected one of"):
        fs.make_frame_source({**PARAMS, "source": "bogus"})


def test_folder_source_plays_the_csv_in_order_and_skips_unreadable_images(tmp_path):
    images = _folder(tmp_path)
    src = fs.make_frame_source({**PARAMS, "folder": str(tmp_path), "exposure_s": 2e-4})
    got = []
    for _ in range(4):
        got += src.poll()
    assert src.finished and src.unreadable == 1 and src.frames == 2
    assert [(f.encoder_count, f.light_index, f.azimuth_deg) for f in got] == [(100, 0, 0.0), (200, 1, 180.0)]
    assert all(np.array_equal(f.image, img) and f.image.dtype == img.dtype for f, img in zip(got, images))
    assert got[0].px_per_mm == pytest.approx(64 / 52.0) and got[0].exposure_s == 2e-4
    assert list(src.on_feed(5, 10.0, 0.01)) == list(src.poll()) == []


def test_folder_source_stops_after_max_frames(tmp_path):
    _folder(tmp_path)
    src = fs.FolderFrameSource(str(tmp_path), max_frames=1)
    assert len(src.poll()) == 1 and src.finished and src.poll() == []


@pytest.mark.parametrize("setup,match", [
    (lambda d: str(d / "nowhere"), r"^parameter folder = '.*nowhere': expected an existing directory of images$"),
    (lambda d: str(d), r"^parameter encoder_csv = .*encoders.csv: cannot read"),
    (lambda d: (d / "encoders.csv").write_text("name,count\na.png,1\n") and str(d),
     r"^parameter encoder_csv = .*: columns \['name', 'count'\]; expected file,encoder_count,light_index$"),
])
def test_a_bad_folder_is_one_clear_line(tmp_path, setup, match):
    with pytest.raises(ValueError, match=match) as err:
        fs.FolderFrameSource(setup(tmp_path))
    assert "\n" not in str(err.value)


def test_a_device_that_does_not_open_is_one_clear_line(tmp_path):
    with pytest.raises(ValueError, match=r"^parameter device = '.*none.avi': cannot open it") as err:
        fs.make_frame_source({**PARAMS, "source": "device", "device": str(tmp_path / "none.avi")})
    assert "\n" not in str(err.value)
