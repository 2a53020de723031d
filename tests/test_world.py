"""The voxel world: statistics against scipy/numpy, the SPEC §1 map targets, generators, the file
format and its errors, coordinates, and the `pursuit-map` CLI."""

from __future__ import annotations

import json
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import ndimage

from pursuit.world.map import main as map_cli_main
from pursuit.world.maps import (
    DEFAULT_STAGE5_SEED,
    NAMED_MAPS,
    ZERO_SHOT_MAPS,
    UnknownMapError,
    load_map,
    stage5_map,
    tiny_map,
    urban_canyon,
)
from pursuit.world.voxel_map import NEIGHBOUR_OFFSETS, MapFormatError, VoxelMap

REPO = Path(__file__).resolve().parent.parent


# ----- independent references -------------------------------------------------------------------
def scipy_components(occ: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """26-connected labels of the free voxels and the sizes of components 1..n."""
    labels, n = ndimage.label(~occ, structure=np.ones((3, 3, 3), dtype=int))
    return labels, np.bincount(labels.ravel(), minlength=n + 1)[1:]


def reference_stats(occ: np.ndarray) -> dict:
    _, sizes = scipy_components(occ)
    thirds = np.array_split(np.arange(occ.shape[2]), 3) if occ.shape[2] % 3 == 0 else None
    bands = [occ[:, :, idx].mean() for idx in thirds] if thirds else None
    free = (~occ).sum()
    return {
        "occupied_fraction": occ.mean(),
        "largest_component_fraction": sizes.max() / free if free else 0.0,
        "band_occupancy": bands,
    }


def is_two_and_a_half_d(occ: np.ndarray) -> bool:
    """Every (x, y) column is occupied from the ground up to its height and free above."""
    height = occ.sum(2)
    return bool((occ == (np.arange(occ.shape[2])[None, None, :] < height[..., None])).all())


# ----- statistics ------------------------------------------------------------------------------
@given(
    seed=st.integers(0, 2**31 - 1),
    shape=st.tuples(st.integers(1, 12), st.integers(1, 12), st.integers(1, 9)),
    density=st.floats(0.0, 0.9),
)
def test_largest_component_matches_scipy(seed, shape, density):
    occ = np.random.default_rng(seed).random(shape) < density
    mask = VoxelMap(occ).largest_free_component().numpy()
    labels, sizes = scipy_components(occ)
    if not sizes.size:
        assert not mask.any()
        return
    assert mask.sum() == sizes.max()
    if (sizes == sizes.max()).sum() == 1:  # a unique largest component must be found exactly
        assert np.array_equal(mask, labels == sizes.argmax() + 1)
    else:
        assert len(np.unique(labels[mask])) == 1


@pytest.mark.parametrize("density", [0.1, 0.35, 0.6])
def test_stats_match_numpy_and_scipy(density):
    occ = np.random.default_rng(7).random((20, 14, 9)) < density
    stats, ref = VoxelMap(occ).stats(), reference_stats(occ)
    assert stats["shape"] == [20, 14, 9] and stats["free_voxels"] == (~occ).sum()
    assert stats["occupied_fraction"] == pytest.approx(ref["occupied_fraction"])
    assert stats["largest_component_fraction"] == pytest.approx(ref["largest_component_fraction"])
    assert stats["band_occupancy"] == pytest.approx(ref["band_occupancy"])


def test_neighbour_offsets_are_the_26_lexicographic_directions():
    offsets = NEIGHBOUR_OFFSETS.tolist()
    assert len(offsets) == 26 and len(set(map(tuple, offsets))) == 26
    assert offsets == sorted(offsets) and [0, 0, 0] not in offsets


# ----- Stage-5 map -----------------------------------------------------------------------------
def test_stage5_meets_spec_targets():
    m = stage5_map()
    occ = m.occupancy.numpy()
    assert m.shape == (52, 52, 18) and m.voxel_size == 6.0
    assert m.extent.tolist() == [312.0, 312.0, 108.0]
    ref = reference_stats(occ)
    assert abs(ref["occupied_fraction"] - 0.127) <= 0.01
    assert ref["largest_component_fraction"] >= 0.95
    for band, target in zip(ref["band_occupancy"], (0.159, 0.121, 0.102)):
        assert abs(band - target) <= 0.015
    assert m.meta["name"] == "stage5" and m.meta["seed"] == DEFAULT_STAGE5_SEED
    assert m.meta["stats"]["band_occupancy"] == pytest.approx(ref["band_occupancy"])
    # Clutter above the ground floors: the map is not 2.5-D, yet the streets stay open at ground level.
    assert not is_two_and_a_half_d(occ)
    assert occ[:, :, 0].mean() < 0.3


def test_stage5_is_deterministic_cached_copy_and_seed_dependent():
    a, b = stage5_map(), stage5_map()
    assert torch.equal(a.occupancy, b.occupancy) and a.content_hash() == b.content_hash()
    a.occupancy[0, 0, 0] = ~a.occupancy[0, 0, 0]
    a.meta["name"] = "changed"
    c = stage5_map()
    assert torch.equal(c.occupancy, b.occupancy) and c.meta["name"] == "stage5"
    assert not torch.equal(stage5_map(1).occupancy, stage5_map(2).occupancy)


# ----- urban canyons ---------------------------------------------------------------------------
@pytest.mark.parametrize("name", sorted(ZERO_SHOT_MAPS))
def test_zero_shot_maps_meet_density_and_connectivity(name):
    density, seed = ZERO_SHOT_MAPS[name]
    m = load_map(name)
    occ = m.occupancy.numpy()
    ref = reference_stats(occ)
    assert m.shape == (52, 52, 18)
    assert abs(ref["occupied_fraction"] - density) <= 0.01
    assert ref["largest_component_fraction"] >= 0.95
    assert is_two_and_a_half_d(occ)
    assert m.meta["seed"] == seed and m.meta["generator"] == "urban_canyon"
    assert torch.equal(m.occupancy, urban_canyon(density, seed).occupancy)


def test_zero_shot_names_are_the_five_densities():
    assert sorted(ZERO_SHOT_MAPS) == [f"canyon_{d}" for d in ("0.08", "0.12", "0.16", "0.20", "0.24")]
    assert [d for d, _ in sorted(ZERO_SHOT_MAPS.values())] == [0.08, 0.12, 0.16, 0.20, 0.24]


@settings(max_examples=10)
@given(density=st.floats(0.08, 0.24), seed=st.integers(0, 10_000))
def test_urban_canyon_hits_any_density_in_range(density, seed):
    occ = urban_canyon(density, seed).occupancy.numpy()
    ref = reference_stats(occ)
    assert abs(ref["occupied_fraction"] - density) <= 0.01
    assert ref["largest_component_fraction"] >= 0.95
    assert is_two_and_a_half_d(occ)


def test_urban_canyon_streets_cross_the_map_free():
    occ = urban_canyon(0.24, 3).occupancy.numpy()
    footprint = occ.any(2)
    # Streets run the full length of the map along both axes.
    assert (~footprint).all(1).any() and (~footprint).all(0).any()


def test_urban_canyon_deterministic_and_seed_dependent():
    a, b = urban_canyon(0.16, 5), urban_canyon(0.16, 5)
    assert torch.equal(a.occupancy, b.occupancy) and a.meta == b.meta
    assert not torch.equal(a.occupancy, urban_canyon(0.16, 6).occupancy)


@pytest.mark.parametrize("density", [0.0, -0.1, 0.9, float("nan")])
def test_urban_canyon_impossible_density_is_one_clear_error(density):
    with pytest.raises(ValueError, match="density") as err:
        urban_canyon(density, 0)
    assert "\n" not in str(err.value)


def test_bad_shape_is_one_clear_error():
    with pytest.raises(ValueError, match="shape"):
        urban_canyon(0.1, 0, shape=(3, 52, 18))


# ----- tiny maps -------------------------------------------------------------------------------
@pytest.mark.parametrize("seed", range(6))
def test_tiny_map(seed):
    m = tiny_map(seed)
    occ = m.occupancy.numpy()
    ref = reference_stats(occ)
    assert m.shape == (16, 16, 6)
    assert abs(ref["occupied_fraction"] - 0.12) <= 0.02
    assert ref["largest_component_fraction"] >= 0.95
    assert torch.equal(m.occupancy, tiny_map(seed).occupancy)


def test_tiny_maps_differ_by_seed_and_take_shape_and_density():
    assert not torch.equal(tiny_map(0).occupancy, tiny_map(1).occupancy)
    m = tiny_map(2, shape=(20, 12, 9), density=0.2)
    assert m.shape == (20, 12, 9)
    assert abs(m.occupancy.float().mean().item() - 0.2) <= 0.03


# ----- files -----------------------------------------------------------------------------------
def test_save_load_round_trip(tmp_path):
    m = tiny_map(3)
    path = tmp_path / "sub" / "tiny.npz"
    m.save(path)
    back = VoxelMap.load(path)
    assert torch.equal(back.occupancy, m.occupancy)
    assert back.voxel_size == m.voxel_size and back.meta == m.meta
    assert back.content_hash() == m.content_hash()
    assert torch.equal(load_map(str(path)).occupancy, m.occupancy)
    with np.load(path, allow_pickle=False) as data:  # a plain format: no pickled objects
        assert {"occupancy", "voxel_size", "meta", "format_version"} <= set(data.files)


def test_content_hash_sees_one_voxel_and_the_voxel_size():
    m = tiny_map(0)
    flipped = m.copy()
    flipped.occupancy[5, 5, 5] = ~flipped.occupancy[5, 5, 5]
    assert flipped.content_hash() != m.content_hash()
    assert VoxelMap(m.occupancy, voxel_size=5.0).content_hash() != m.content_hash()


def _write_npz(path, **arrays):
    np.savez(path, **arrays)
    return path


def _bad_files(tmp_path) -> dict[str, Path]:
    good = tmp_path / "good.npz"
    tiny_map(0).save(good)
    blob = good.read_bytes()
    files = {
        "random bytes": tmp_path / "noise.npz",
        "truncated": tmp_path / "truncated.npz",
        "text": tmp_path / "text.npz",
    }
    files["random bytes"].write_bytes(np.random.default_rng(0).bytes(500))
    files["truncated"].write_bytes(blob[: len(blob) // 2])
    files["text"].write_text("not a map\n")
    meta = np.array(json.dumps({"name": "x"}))
    files["wrong shape"] = _write_npz(tmp_path / "flat.npz", occupancy=np.zeros((4, 4), np.uint8),
                                      voxel_size=np.array(6.0), meta=meta)
    files["not 0/1"] = _write_npz(tmp_path / "values.npz", occupancy=np.full((4, 4, 4), 7, np.uint8),
                                  voxel_size=np.array(6.0), meta=meta)
    files["float occupancy"] = _write_npz(tmp_path / "float.npz", occupancy=np.zeros((4, 4, 4)),
                                          voxel_size=np.array(6.0), meta=meta)
    files["missing key"] = _write_npz(tmp_path / "nokey.npz", occupancy=np.zeros((4, 4, 4), np.uint8))
    files["bad voxel size"] = _write_npz(tmp_path / "size.npz", occupancy=np.zeros((4, 4, 4), np.uint8),
                                         voxel_size=np.array([1.0, 2.0]), meta=meta)
    files["negative voxel size"] = _write_npz(tmp_path / "neg.npz", occupancy=np.zeros((4, 4, 4), np.uint8),
                                              voxel_size=np.array(-6.0), meta=meta)
    files["meta not json"] = _write_npz(tmp_path / "meta.npz", occupancy=np.zeros((4, 4, 4), np.uint8),
                                        voxel_size=np.array(6.0), meta=np.array("{oops"))
    files["meta not a dict"] = _write_npz(tmp_path / "list.npz", occupancy=np.zeros((4, 4, 4), np.uint8),
                                          voxel_size=np.array(6.0), meta=np.array("[1, 2]"))
    # A member whose compressed bytes are damaged but whose zip directory is intact.
    damaged = bytearray(blob)
    with zipfile.ZipFile(good) as archive:
        info = archive.getinfo("occupancy.npy")
    start = info.header_offset + 30 + len(info.filename) + len(info.extra) + 20
    damaged[start : start + 40] = bytes(40)
    files["damaged member"] = tmp_path / "damaged.npz"
    files["damaged member"].write_bytes(bytes(damaged))
    files["missing"] = tmp_path / "absent.npz"
    return files


def test_bad_files_raise_one_clear_map_format_error(tmp_path):
    for why, path in _bad_files(tmp_path).items():
        with pytest.raises(MapFormatError) as err:
            VoxelMap.load(path)
        message = str(err.value)
        assert str(path) in message and "\n" not in message, why
        assert "pursuit-map save" in message or "expected" in message, why


# ----- coordinates -----------------------------------------------------------------------------
@given(i=st.integers(0, 51), j=st.integers(0, 51), k=st.integers(0, 17))
def test_voxel_world_conversion(i, j, k):
    m = stage5_map()
    index = torch.tensor([i, j, k])
    centre = m.voxel_to_world(index)
    assert torch.allclose(centre, (index.float() + 0.5) * 6.0)
    assert torch.equal(m.world_to_voxel(centre), index)
    corner = index.float() * 6.0  # a voxel's lower corner belongs to it, its upper one to the next
    assert torch.equal(m.world_to_voxel(corner), index)
    assert torch.equal(m.world_to_voxel(corner - 1e-3), index - 1)
    assert bool(m.is_occupied(centre)) == bool(m.occupancy[i, j, k])
    assert int(m.flat_index(index)) == (i * 52 + j) * 18 + k


def test_outside_the_world_counts_as_occupied():
    m = tiny_map(0)
    free_centre = m.voxel_to_world(torch.nonzero(~m.occupancy)[0])
    outside = torch.tensor([[-0.1, 10, 10], [10, -3, 10], [10, 10, -0.01], [96.0, 10, 10], [10, 96.5, 10],
                            [10, 10, 36.0], [1e6, -1e6, 1e6]])
    assert m.is_occupied(outside).all()
    assert not m.in_bounds_voxel(m.world_to_voxel(outside)).any()
    assert not bool(m.is_occupied(free_centre))
    points = torch.rand(4, 5, 3) * 100  # any leading shape
    assert m.is_occupied(points).shape == (4, 5)


# ----- names and CLI ---------------------------------------------------------------------------
def test_load_map_by_name_and_unknown_name():
    assert load_map("stage5").meta["name"] == "stage5"
    assert load_map("tiny").shape == (16, 16, 6)
    assert load_map("tiny_canyon").shape == (16, 16, 6)
    with pytest.raises(UnknownMapError) as err:
        load_map("stage6")
    message = str(err.value)
    assert "\n" not in message and all(name in message for name in NAMED_MAPS)


def test_cli_preview_writes_a_png_that_decodes(tmp_path):
    import matplotlib.image

    out = tmp_path / "tiny.png"
    assert map_cli_main(["preview", "tiny", "--out", str(out), "--dpi", "40"]) == 0
    image = matplotlib.image.imread(out)
    assert image.ndim == 3 and image.shape[0] > 100 and image.shape[1] > 200
    assert image[..., :3].std() > 0.05  # not a blank canvas


def test_cli_stats_and_save(tmp_path, capsys):
    assert map_cli_main(["stats", "tiny"]) == 0
    printed = json.loads(capsys.readouterr().out)
    assert printed["occupied_fraction"] == pytest.approx(tiny_map().stats()["occupied_fraction"])
    assert printed["content_hash"] == tiny_map().content_hash()
    out = tmp_path / "m.npz"
    assert map_cli_main(["save", "tiny_canyon", "--out", str(out)]) == 0
    assert torch.equal(VoxelMap.load(out).occupancy, load_map("tiny_canyon").occupancy)


def test_cli_errors_are_one_line_and_exit_2(tmp_path, capsys):
    bad = tmp_path / "bad.npz"
    bad.write_text("garbage")
    missing = str(tmp_path / "nope.npz")
    for argv in (["stats", "no_such_map"], ["stats", str(bad)], ["preview", missing, "--out", "x.png"]):
        assert map_cli_main(argv) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and err.startswith("pursuit-map: error:"), err


def test_console_script_in_a_fresh_process():
    """Runs as a user would; importing `pursuit.world.map` first also guards the maps/world import order."""
    script = Path(sys.executable).parent / "pursuit-map"
    command = [str(script)] if script.exists() else [sys.executable, "-m", "pursuit.world.map"]
    run = dict(capture_output=True, text=True, cwd=REPO, timeout=120)
    ok = subprocess.run([*command, "stats", "tiny_canyon"], **run)
    assert ok.returncode == 0, ok.stderr
    assert json.loads(ok.stdout)["shape"] == [16, 16, 6]
    bad = subprocess.run([*command, "stats", "nowhere"], **run)
    assert bad.returncode == 2 and bad.stderr.count("\n") == 1 and "unknown map" in bad.stderr
