"""Codebook files record portable provenance, never the build machine's paths."""

from __future__ import annotations

import json

from vsynth.pipelines.codebook import _provenance


def test_codebook_provenance_names_the_corpora():
    sources = ["/data/grid_s1/video/bbaf2n.mpg", "/data/grid_s1/video/bbal8p.mpg",
               "/elsewhere/takes/t1.mp4", ""]
    p = _provenance(sources, {"x": "no alignment"})
    assert p == {"corpora": ["grid_s1", "takes"], "n_tracks": 4, "n_skipped": 1}
    assert json.dumps(p).count("/") == 0
