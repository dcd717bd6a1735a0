"""``vsynth speech``: timed phones for a text, pronunciations, and aligned-corpus figures.

:func:`text_phones` times a text (duration model) or aligns it to a recording;
:func:`pronunciations` looks words up (letter-to-sound for the unknown ones);
:func:`inventory_file` counts the phones and triphones of a folder of TextGrids and
:func:`durations_file` fits a duration model to them. :func:`speak_in_background` has a
voice speak while the caller does something else (``vsynth say`` loads the speaker).
"""

from __future__ import annotations

import json
import os
import threading
from concurrent.futures import Future
from pathlib import Path

from vsynth.errors import SpeechError, UsageError
from vsynth.npzfile import atomic_write_bytes
from vsynth.speech import (
    Aligner,
    DurationModel,
    Lexicon,
    default_lexicon,
    evaluate_durations,
    fit_corpus,
    format_inventory,
    load_audio,
    normalise_text,
    phone_inventory,
    read_textgrid,
    text_to_phones,
    write_textgrid,
)
from vsynth.speech.voice import load_voice

__all__ = ["text_phones", "pronunciations", "inventory_file", "durations_file",
           "speak_in_background"]


def text_phones(text: str, rate: float = 1.0, durations=None, audio=None, textgrid=None
                ) -> list[tuple[str, float, float]]:
    """Timed phones ``[(phone, start_s, end_s), ...]`` of ``text``: predicted by the
    duration model (``durations``, a model JSON; default the bundled one) at speaking
    ``rate``, or force-aligned to the recording ``audio``; also written to ``textgrid``
    when given."""
    if not text.strip():
        raise UsageError("nothing to say: the text is empty")
    words = None
    if audio:
        al = Aligner().align(load_audio(audio), 16000, text)
        phones, words = al.phones, al.words
    else:
        model = DurationModel.load(durations) if durations else None
        phones = text_to_phones(text, rate=rate, durations=model)
    if textgrid:
        write_textgrid(textgrid, words or [], phones)
    return phones


def pronunciations(words, g2p: bool = True) -> list[tuple[str, list[str], bool]]:
    """``(token, phones with stress, in the dictionary)`` for each pronunciation of each
    normalised token of ``words``; without ``g2p`` an unknown word raises (one error
    listing every unknown word)."""
    lex = Lexicon(g2p=g2p)
    toks = normalise_text(" ".join(words))
    lex.transcribe(toks)
    return [(t, pron, lex.known(t)) for t in toks for pron in lex.pronunciations(t, stress=True)]


def _textgrids(folder: Path) -> list[tuple[str, list, list]]:
    """``(name, words, phones)`` of each TextGrid of ``folder`` (empty labels -> ``sil``)."""
    files = sorted(folder.glob("*.TextGrid"))
    if not files:
        raise SpeechError(f"{folder}: no .TextGrid files")
    out = []
    for f in files:
        tiers = read_textgrid(f)
        if "words" not in tiers or "phones" not in tiers:
            raise SpeechError(f"{f}: needs tiers 'words' and 'phones'")
        fix = [[s._replace(label=s.label or "sil") for s in tiers[t]] for t in ("words", "phones")]
        out.append((f.stem, fix[0], fix[1]))
    return out


def inventory_file(folder: str | os.PathLike, top: int = 20,
                   json_out: str | os.PathLike | None = None) -> str:
    """The phone and triphone counts of a folder of TextGrids as a table (the ``top``
    triphones); the full counts go to ``json_out`` when given."""
    inv = phone_inventory(p for _, _, p in _textgrids(Path(folder)))
    if json_out:
        atomic_write_bytes(json_out, json.dumps(inv, indent=1).encode())
    return format_inventory(inv, top=top)


def durations_file(folder: str | os.PathLike, out: str | os.PathLike | None = None,
                   holdout: int = 5, ridge: float = 1.0, source: str | None = None
                   ) -> dict | None:
    """Fit a duration model to a folder of TextGrids and write it to ``out``.

    With ``holdout`` > 1, every ``holdout``-th clip (sorted by name) is first held out of
    a fit to evaluate it; returns that evaluation (None without one). ``source`` describes
    (and credits) the corpus in the model (default: the folder's name).
    """
    utts = _textgrids(Path(folder))
    lex = default_lexicon()
    res = None
    if holdout and holdout > 1:
        test = [(w, p) for i, (_, w, p) in enumerate(utts) if i % holdout == 0]
        train = [(w, p) for i, (_, w, p) in enumerate(utts) if i % holdout != 0]
        model = fit_corpus(train, lex, ridge=ridge)
        res = evaluate_durations(model, train, test, lex)
        res.update(n_train_clips=len(train), n_test_clips=len(test))
    model = fit_corpus([(w, p) for _, w, p in utts], lex, ridge=ridge)
    model.info["source"] = source or Path(folder).resolve().name
    model.info["n_clips"] = len(utts)
    if out:
        model.save(out)
    return res


def speak_in_background(spec: str | os.PathLike | None, text: str, rate: float = 1.0
                        ) -> Future:
    """``load_voice(spec).synthesise(text, rate)`` in a background thread.

    The CLI speaks this way while it imports and loads the speaker: loading the model and
    synthesising run in onnxruntime's C++ (and the phonemiser's C) without the GIL, so on
    two cores they are off the critical path (measured: the voice was ready before the
    speaker, every time).

    Returns
    -------
    concurrent.futures.Future
        Its ``result()`` is the :class:`~vsynth.speech.voice.Speech`, or raises what
        loading or speaking raised.
    """
    future: Future = Future()

    def speak():
        try:
            future.set_result(load_voice(spec).synthesise(text, rate))
        except BaseException as e:  # handed to the caller, raised by future.result()
            future.set_exception(e)

    threading.Thread(target=speak, name="vsynth-voice", daemon=True).start()
    return future
