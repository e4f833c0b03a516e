"""Building blocks of the numpy reference against the spec's test vectors, plus robustness."""
from __future__ import annotations

import numpy as np
import pytest

from addon.core import evaluator, prng, schema, tables
from addon.core.kernel_params import to_kernel

F32 = np.float32


@pytest.fixture(scope="module")
def authors(shared_dir):
    return tables.load_tables(shared_dir / "reference" / "tables")


def test_phi_vectors(authors):
    n = np.array([0, 1, 1023, 1024, -1, -1025], np.int32)
    assert prng.phi(authors.perm, n).tolist() == [673, 514, 1023, 673, 1023, 1023]


@pytest.mark.parametrize("a,b,state,draws", [
    (0, 0, 26870580, [0.0881531239, 0.0608124733, 0.821807623, -0.929524183]),
    (105, 110, 16810393, [-0.958995759, 0.728084207, 0.356665254, -0.344673097]),
    (3, 110, 3670284, [-0.241741776, -0.201752901, -0.076554656, -0.707228899]),
    (1213, 1207, 10322159, [0.0192584991, -0.90610379, 0.227968574, -0.0249407887]),
    (1509, 1512, 30212524, [-0.942766368, 0.148197889, 0.700765967, 0.109445214]),
])
def test_seeding_and_draws(authors, a, b, state, draws):
    s = prng.seeding(authors.perm, np.array([a], np.int32), np.array([b], np.int32))
    assert int(s[0]) == state
    _, got = prng.draws(s, 4)
    assert [F32(g[0]) for g in got] == [F32(d) for d in draws]


def test_draw_saturates_to_one():
    # a post-multiplication state >= 4294967168 gives exactly 1.0 (spec §2.4)
    target = np.uint64(4294967200)
    inv = pow(3039177861, -1, 1 << 32)
    pre = np.array([(int(target) * inv) % (1 << 32)], np.uint32)
    assert prng.next_draw(pre)[1][0] == F32(1.0)


def test_unsigned_conversion():
    got = prng.to_u32_bits(np.array([-0.5, -1.0, -37.2, 7.9, np.nan, 5e9], F32)).view(np.uint32)
    assert got.tolist() == [0, 4294967295, 4294967295, 7, 4294967295, 4294967295]


def test_cnoise_vectors(authors):
    pts = np.array([[2.25, 0.75], [12.5, 5.5], [-0.5, 3.25]], F32)
    got = evaluator._cnoise2d(authors.perm, authors.noise, pts[:, 0], pts[:, 1])
    assert got.tolist() == [F32(-0.155474156), F32(0.0822554976), F32(0.130577207)]


def test_irregular_pave_vector(authors):
    from addon.core import tilings
    cx, cy, hx, hy = tilings.pavement(authors.perm, 0, 1, 0, (0.8, 0.8), np.array([105]), np.array([110]), 0, 0)
    # cell (X_c, Y_r) = (105, 110) is the centre cell (index 4) of the 3x3 block of (105, 110)
    assert (cx[0, 4], cy[0, 4]) == (F32(105.588608), F32(110.542412))
    assert (hx[0, 4], hy[0, 4]) == (F32(0.708191335), F32(0.157282203))


def _random_params(rng):
    p = {}
    for par in schema.ALL_PARAMS:
        if par.kind == "enum":
            p[par.name] = int(rng.choice(par.choice_values))
        elif par.kind == "int":
            p[par.name] = int(rng.integers(int(par.min), int(par.max) + 1))
        else:
            p[par.name] = float(F32(rng.uniform(par.min, par.max)))
    if p["feature_min_kernels"] > p["feature_max_kernels"]:
        p["feature_min_kernels"], p["feature_max_kernels"] = p["feature_max_kernels"], p["feature_min_kernels"]
    return schema.validate(p)


@pytest.mark.slow
def test_random_parameter_sets_are_finite_and_deterministic():
    """2000 parameter sets over the schema's ranges: finite output, same input -> same output."""
    rng = np.random.default_rng(20201217)
    u, v = np.meshgrid(np.linspace(0, 1, 6, dtype=F32), np.linspace(0, 1, 6, dtype=F32))
    bad = []
    for k in range(2000):
        p = _random_params(rng)
        zoom = evaluator.domain_zoom(p, 400, "uv")
        val, rnd = evaluator.evaluate(p, u, v, zoom)
        if not (np.all(np.isfinite(val)) and np.all(np.isfinite(rnd)) and np.all(val >= 0)):
            bad.append((k, p))
        if k % 100 == 0:
            again = evaluator.evaluate(p, u, v, zoom)
            assert np.array_equal(val, again[0]) and np.array_equal(rnd, again[1])
    assert not bad, f"{len(bad)} non-finite parameter sets, first: {bad[0]}"


def test_default_parameters_render():
    out = evaluator.render(schema.defaults(), 32)
    assert out["pptbf"].shape == (32, 32) and np.all(np.isfinite(out["pptbf"]))
    assert out["pptbf"].std() > 0
    assert 0 <= out["random"].min() and out["random"].max() <= 1


def test_kernel_values_match_oracle_uniforms(shared_dir, oracle_index):
    """Host conversions (spec §1.2) reproduce the uniforms the oracle uploaded, bit for bit."""
    from addon.core import params_io
    names = {"uRotation": "alpha", "uFeaturePhase": "phase", "uFeatureDeltaorient": "orientation",
             "uResolution": "resolution", "uPointProcessTilingType": "tiling", "uFeatureNpmax": "jmax"}
    for entry in oracle_index["files"][:40]:
        p = params_io.read_paper(shared_dir / "reference" / "params" / entry["category"] / f"{entry['name']}.txt")
        kp = to_kernel(p)
        for uniform, field in names.items():
            assert F32(getattr(kp, field)) == F32(entry["uniforms"][uniform]), (entry["name"], uniform)


def test_every_tiling_code_renders_its_own_structure():
    """All 18 tiling codes give finite maps; codes differing in tiling give different maps."""
    base = schema.defaults()
    seen = {}
    for code in range(18):
        p = dict(base, tiling_type=code, jittering=0.7, resolution=60)
        out = evaluator.render(p, 48)["pptbf"]
        assert np.all(np.isfinite(out)) and out.std() > 0, code
        seen[code] = out
    for a in range(18):
        for b in range(a + 1, 18):
            assert not np.array_equal(seen[a], seen[b]), (a, b)
