"""A small synthetic face model and codebook: phones drive known parameter patterns."""

import numpy as np

from vsynth.codebook import build_codebook
from vsynth.model import Components, build_face_model

PHONE_SEQS = [["sil", "B", "IH", "N", "B", "L", "UW", "sil"],
              ["sil", "P", "L", "EY", "S", "R", "EH", "D", "sil"],
              ["sil", "S", "EH", "T", "G", "R", "IY", "N", "sp", "AE", "T", "sil"],
              ["sil", "L", "AY", "B", "L", "UW", "W", "IH", "TH", "sil"],
              ["sil", "B", "IH", "N", "G", "R", "IY", "N", "sil"]]


def small_model(seed=0):
    rng = np.random.default_rng(seed)
    base = np.array([[10, 10], [40, 10], [25, 25], [12, 40], [38, 40], [25, 48.0], [25, 33]])
    shapes = base + rng.normal(scale=1.5, size=(30, 7, 2)) + 5
    images = [np.clip(rng.normal(128, 40, (64, 64, 3)), 0, 255).astype(np.uint8)
              for _ in shapes]
    return build_face_model(images, shapes,
                            Components(shape_variance=0.999, appearance_variance=0.99),
                            reference_pixels=None)   # the tiny faces at their own size


def phone_value(model, label):
    """A fixed parameter target per phone (deterministic from the label)."""
    r = np.random.default_rng(sum(map(ord, label)))
    v = np.zeros(model.n_params, np.float32)
    L = model.layout
    v[L["shape"]] = r.normal(size=model.n_shape) * np.sqrt(model.shape.pca.variances)
    v[L["appearance"]] = r.normal(size=model.n_appearance) * np.sqrt(
        model.appearance.pca.variances)
    return v


def sentence(model, labels, fps=25.0, seed=0):
    """Frames that move smoothly between phone targets, and the phones' timings."""
    r = np.random.default_rng(seed)
    durs = r.uniform(0.06, 0.2, len(labels))
    durs[0] = durs[-1] = 0.3
    edges = np.concatenate([[0], np.cumsum(durs)])
    n = int(np.ceil(edges[-1] * fps))
    t = (np.arange(n) + 0.5) / fps
    centres = (edges[:-1] + edges[1:]) / 2
    targets = np.stack([phone_value(model, p) for p in labels])
    params = np.stack([np.interp(t, centres, targets[:, k]) for k in range(model.n_params)], 1)
    params[:, :6] = model.mean_params()[:6]
    spans = zip(labels, edges[:-1], edges[1:], strict=True)
    phones = [(p, float(a), float(b)) for p, a, b in spans]
    return params.astype(np.float32), phones


def small_codebook(model):
    sents = []
    for i, labels in enumerate(PHONE_SEQS * 2):
        params, phones = sentence(model, labels, seed=i)
        sents.append((f"s{i:02d}", params, phones))
    return build_codebook(model, sents)


def eval_sentences(model, repeats=2):
    """The fixture sentences as the evaluation's EvalSentence records, named s00, s01, ..."""
    from vsynth.evaluate.protocol import EvalSentence
    return [EvalSentence(f"s{i:02d}", *sentence(model, labels, seed=i))
            for i, labels in enumerate(PHONE_SEQS * repeats)]


def sentence_audio(phones, rate=16000, seed=0):
    """A recording that sounds the phones (float32 mono, ``rate`` Hz): each speech phone a
    voiced buzz at 120 Hz through a resonance set by the label, pauses faint noise."""
    r = np.random.default_rng(seed)
    n = int(np.ceil(phones[-1][2] * rate))
    t = np.arange(n) / rate
    out = 1e-3 * r.standard_normal(n)
    for label, a, b in phones:
        if label in ("sil", "sp"):
            continue
        i, j = int(a * rate), min(int(b * rate), n)
        formant = 300.0 + (sum(map(ord, label)) * 37) % 2500
        buzz = sum(np.sin(2 * np.pi * 120 * k * t[i:j]) / k for k in range(1, 30)
                   if abs(120 * k - formant) < 400)
        out[i:j] += 0.2 * np.asarray(buzz) + 0.01 * r.standard_normal(j - i)
    return np.clip(out, -1, 1).astype(np.float32)
