"""Every input form gives the same result: numpy arrays (contiguous or strided), PIL images,
paths; an NxHxWx3 batch; and the GIL is released while the GPU works."""

import threading
import time

import numpy as np
from PIL import Image

import gated_ssd


def same(a: gated_ssd.Frame, b: gated_ssd.Frame):
    assert a.ok and b.ok
    assert (a.width, a.height, a.dispatched) == (b.width, b.height, b.dispatched)
    assert a.gate_prob == b.gate_prob
    assert np.array_equal(a.boxes, b.boxes) and np.array_equal(a.scores, b.scores)
    assert a.labels.tolist() == b.labels.tolist()


def test_array_pil_and_path_agree(det, repo):
    # PNG: PIL and the engine's decoder give the same pixels.
    p = repo / "tests/fixtures/images/shipped_cam0.png"
    pil = Image.open(p)
    arr = np.asarray(pil.convert("RGB"))
    by_path, by_pil, by_array = det.detect([p, pil, arr])
    same(by_path, by_array)
    same(by_pil, by_array)
    assert by_array.dispatched and len(by_array) > 0
    assert by_array.boxes.dtype == np.float32 and by_array.boxes.shape == (len(by_array), 4)
    assert by_array.scores.dtype == np.float32 and by_array.labels.dtype == np.int64
    assert (by_array.width, by_array.height) == pil.size
    assert np.all(by_array.scores >= det.score_threshold)
    assert set(by_array.names) <= set(det.classes[1:])


def test_strided_array_reads_like_its_copy(det, repo):
    arr = np.asarray(Image.open(repo / "tests/fixtures/images/shipped_cam2.png").convert("RGB"))
    flipped = arr[:, ::-1]  # negative column stride: made contiguous before the engine reads it
    bgr_view = np.ascontiguousarray(arr[..., ::-1])[..., ::-1]  # channel stride -1
    a, b, c = det.detect([flipped, np.ascontiguousarray(flipped), bgr_view])
    same(a, b)
    same(det.detect([arr])[0], c)


def test_batch_array_is_split_into_frames(det):
    rng = np.random.default_rng(7)
    batch = rng.integers(0, 256, size=(2, 64, 80, 3), dtype=np.uint8)
    a = det.detect(batch)
    b = det.detect([batch[0], batch[1]])
    for x, y in zip(a, b):
        same(x, y)


def test_gil_is_released_while_the_gpu_works(det, six_cam_frames):
    paths = [str(p) for p in six_cam_frames]
    done = threading.Event()
    result = {}

    def work():
        result["frames"] = det.detect(paths)
        done.set()

    t = threading.Thread(target=work)
    ticks = 0
    start = time.perf_counter()
    t.start()
    while not done.is_set():
        ticks += 1
        time.sleep(0.001)
    t.join()
    took = time.perf_counter() - start
    assert len(result["frames"]) == 6
    # With the GIL held for the call this thread could not run at all until it returned.
    print(f"{ticks} ticks of the main thread during a {took:.2f} s call")
    assert ticks >= 10 and took > 0.05
