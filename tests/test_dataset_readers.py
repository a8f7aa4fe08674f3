"""Dataset readers (`jfmaps.data.datasets`): manifests and plain folders, and their bad input
(each refused with a message naming the file, the line where there is one, and the remedy)."""

import json

import numpy as np
import pytest
from conftest import SHARED, grid

from jfmaps import save_mesh
from jfmaps.data import load_pair, open_dataset, read_folder, read_manifest
from jfmaps.data.truth import load_ground_truth

N = 30  # vertices of the 6 x 5 grid


@pytest.fixture
def folder(tmp_path):
    """A folder of three grid meshes a, b, c with corres/X.vts (reversed order on b) and a
    mirror list on a."""
    d = tmp_path / "set"
    (d / "corres").mkdir(parents=True)
    m = grid()
    for name in "abc":
        save_mesh(m, d / f"{name}.off")
    idx = np.arange(1, N + 1)
    np.savetxt(d / "corres" / "a.vts", idx, fmt="%d")
    np.savetxt(d / "corres" / "b.vts", idx[::-1], fmt="%d")
    np.savetxt(d / "corres" / "c.vts", idx, fmt="%d")
    np.savetxt(d / "corres" / "a.sym.vts", idx[::-1], fmt="%d")
    return d


def write_manifest(path, sets, split="bench"):
    path.write_text(json.dumps({"format": {"mesh": "OFF"}, split: sets}))
    return path


def test_folder_all_pairs_and_ground_truth(folder):
    ds = read_folder(folder)
    assert [p.name for p in ds.pairs] == ["set:a-b", "set:a-c", "set:b-c"]
    assert len(ds.meshes) == 3 and all(p.gt == "vts_common" for p in ds.pairs)
    pair = load_pair(ds.pairs[0])
    assert np.array_equal(pair.gt.idx1, np.arange(N)) and np.array_equal(pair.gt.idx2, np.arange(N)[::-1])
    assert pair.gt.has_sym and np.array_equal(pair.gt.idx1_sym, np.arange(N)[::-1])
    assert not ds.pairs[2].has_sym  # neither b nor c has a mirror list


def test_folder_pairs_list(folder):
    (folder / "pairs.txt").write_text("# source target\nc a\nb c\n")
    assert [p.name for p in read_folder(folder).pairs] == ["set:c-a", "set:b-c"]
    (folder / "pairs.txt").write_text("c a\nb\n")
    with pytest.raises(ValueError, match=r"pairs.txt:2: expected two mesh names"):
        read_folder(folder)
    (folder / "pairs.txt").write_text("c zebra\n")
    with pytest.raises(ValueError, match=r"pairs.txt:1: no mesh named 'zebra'"):
        read_folder(folder)


def test_folder_without_ground_truth(folder, tmp_path):
    (folder / "corres" / "c.vts").unlink()
    with pytest.raises(FileNotFoundError, match=r"no ground truth for c.off"):
        read_folder(folder)
    bare = tmp_path / "bare"
    bare.mkdir()
    for name in "ab":
        save_mesh(grid(), bare / f"{name}.off")
    with pytest.raises(FileNotFoundError, match="no corres/ folder"):
        read_folder(bare)
    with pytest.raises(FileNotFoundError, match="no such manifest or folder"):
        open_dataset(tmp_path / "nowhere")


@pytest.mark.parametrize(
    "content, message",
    [
        ("1\n2\nthree\n", r"b.vts:3: not an integer: 'three'"),
        ("1\n2.5\n", r"b.vts:2: not an integer"),
        ("1\n0\n", r"b.vts:2: index 0 in a 1-based .vts file"),
        ("1\n2\n31\n", r"b.vts:3: index 31 in the .vts file is out of range for a mesh of 30 vertices"),
        ("", r"b.vts: the .vts file is empty"),
        ("\n".join(map(str, range(1, 30))) + "\n", r"b.vts: 29 lines where .*a.vts has 30;.*wrong length"),
    ],
    ids=["word", "fraction", "zero", "range", "empty", "length"],
)
def test_malformed_vts(folder, content, message):
    (folder / "corres" / "b.vts").write_text(content)
    spec = read_folder(folder).pairs[0]  # paths only: nothing read yet
    with pytest.raises(ValueError, match=message):
        load_ground_truth(spec, N, N)


def test_manifest(folder, tmp_path):
    man = write_manifest(
        tmp_path / "manifest.json",
        {
            "grid": {
                "files": {n: f"set/{n}.off" for n in "abc"},
                "gt": "vts_common (template)",
                "sym": "vts_sym",
                "pairs": [["a", "b"], ["b", "a"]],
            },
            "same": {
                "files": {n: f"set/{n}.off" for n in "ab"},
                "gt": "identity",
                "sym": "set/corres/a.sym.vts: line i holds the mirror of vertex i",
                "pairs": [["a", "b"]],
            },
        },
    )
    ds = read_manifest(man)  # one split: no need to name it
    assert [p.name for p in ds.pairs] == ["grid:a-b", "grid:b-a", "same:a-b"]
    assert ds.pairs[0].sym1 is not None and ds.pairs[1].sym1 is None and ds.pairs[1].sym2 is not None
    assert [p.name for p in open_dataset(tmp_path, sets=["same"]).pairs] == ["same:a-b"]
    gt = load_pair(ds.pairs[2]).gt
    assert np.array_equal(gt.idx1, np.arange(N)) and np.array_equal(gt.idx1_sym, np.arange(N)[::-1])
    assert man.resolve() in ds.inputs and (folder / "corres" / "a.vts").resolve() in ds.inputs


def test_manifest_bad_input(folder, tmp_path):
    with pytest.raises(FileNotFoundError, match="no such manifest"):
        read_manifest(tmp_path / "manifest.json")
    sets = {"grid": {"files": {n: f"set/{n}.off" for n in "ab"}, "gt": "vts_common", "pairs": [["a", "b"]]}}
    man = write_manifest(tmp_path / "manifest.json", sets)
    with pytest.raises(ValueError, match=r"no split 'test'; choose one of bench"):
        read_manifest(man, "test")
    with pytest.raises(ValueError, match=r"unknown set 'grd' in split 'bench'; choose among grid"):
        read_manifest(man, "bench", ["grd"])
    data = json.loads(man.read_text())
    data["tests"] = sets
    man.write_text(json.dumps(data))
    with pytest.raises(ValueError, match=r"splits bench, tests; give it with --split"):
        read_manifest(man)
    man.write_text(json.dumps({"bench": dict(sets, grid=dict(sets["grid"], gt="mirror"))}))
    with pytest.raises(ValueError, match=r"set 'grid': gt 'mirror' is not one of"):
        read_manifest(man)
    man.write_text(json.dumps({"bench": dict(sets, grid=dict(sets["grid"], files={"a": "set/a.off", "b": "x.off"}))}))
    with pytest.raises(FileNotFoundError, match=r"mesh 'b': no such file .*x.off"):
        read_manifest(man)
    man.write_text(
        json.dumps(
            {
                "bench": dict(
                    sets,
                    grid=dict(sets["grid"], sym="vts_sym", pairs=[["b", "c"]], files={n: f"set/{n}.off" for n in "bc"}),
                )
            }
        )
    )
    with pytest.raises(FileNotFoundError, match=r"'sym' is given but neither b.sym.vts nor c.sym.vts exists"):
        read_manifest(man)
    man.write_text('{"bench": {\n  "grid": [}')
    with pytest.raises(ValueError, match=r"manifest.json:2: not valid JSON"):
        read_manifest(man)


@pytest.mark.skipif(SHARED is None, reason="shared data not available")
def test_shared_manifest_lists_every_pair():
    data = json.loads((SHARED / "manifest.json").read_text())
    ds = read_manifest(SHARED, "bench", ["faust_5k", "tosca_5k"])
    assert len(ds.pairs) == len(data["bench"]["faust_5k"]["pairs"]) + len(data["bench"]["tosca_5k"]["pairs"]) == 17
    assert all(p.has_sym for p in ds.pairs) and len(ds.meshes) == 19
    cross = read_manifest(SHARED, "tests", ["faust_cross"]).pairs[0]
    assert cross.vts1.name == "sampleID.vts" and cross.sym2 is not None
