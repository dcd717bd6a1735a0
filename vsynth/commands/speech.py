"""``vsynth speech``: the speech front end from the command line.

- ``vsynth speech phones "text"``: timed phones for text (or ``--audio FILE`` aligned).
- ``vsynth speech pronounce WORD...``: lexicon look-up with letter-to-sound fallback.
- ``vsynth speech inventory DIR``: phone and triphone counts of aligned TextGrids.
- ``vsynth speech durations DIR -o model.json``: fit (and evaluate) a duration model.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from vsynth.commands.options import (
    float_range,
    input_dir,
    input_file,
    nonnegative_float,
    nonnegative_int,
    output_file,
    positive_int,
)
from vsynth.errors import UsageError

__all__ = ["register"]


def register(subparsers) -> None:
    p = subparsers.add_parser("speech", help="text to phones, lexicon, inventory, durations",
                              description=__doc__,
                              formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="speech_command", metavar="ACTION", required=True)

    ph = sub.add_parser("phones", help="timed phones for a text (or a recording)")
    ph.add_argument("text", help="the text to say (the transcript with --audio)")
    ph.add_argument("--rate", type=float_range(0.25, 4), default=1.0,
                    help="speaking rate, 0.25 to 4 (2 = twice as fast)")
    ph.add_argument("--durations", type=input_file, default=None, help="duration model JSON")
    ph.add_argument("--audio", type=input_file, default=None,
                    help="align the text to this recording instead of predicting durations")
    ph.add_argument("--textgrid", type=output_file(".textgrid"), default=None,
                    help="also write a TextGrid")
    ph.add_argument("--json", action="store_true", help="print JSON instead of a table")
    ph.set_defaults(func=_phones)

    pr = sub.add_parser("pronounce", help="pronunciations of words")
    pr.add_argument("words", nargs="+")
    pr.add_argument("--no-g2p", action="store_true",
                    help="fail on words not in the dictionary instead of guessing")
    pr.set_defaults(func=_pronounce)

    inv = sub.add_parser("inventory", help="phone and triphone counts of aligned TextGrids")
    inv.add_argument("folder", type=input_dir, help="folder of *.TextGrid (from vsynth align)")
    inv.add_argument("--top", type=positive_int, default=20, help="triphones to list")
    inv.add_argument("--json", type=output_file(".json"), default=None,
                     help="write the full counts here")
    inv.set_defaults(func=_inventory)

    du = sub.add_parser("durations", help="fit a duration model to aligned TextGrids")
    du.add_argument("folder", type=input_dir, help="folder of *.TextGrid (from vsynth align)")
    du.add_argument("-o", "--output", type=output_file(".json"), default=None,
                    help="model JSON to write")
    du.add_argument("--holdout", type=nonnegative_int, default=5,
                    help="hold out every Nth clip (sorted by name) for evaluation; 0 = none")
    du.add_argument("--ridge", type=nonnegative_float, default=1.0)
    du.add_argument("--source", default=None,
                    help="description (and credit) of the corpus, stored in the model")
    du.set_defaults(func=_durations)


def _phones(args) -> int:
    from vsynth.speech import (
        Aligner,
        DurationModel,
        load_audio,
        text_to_phones,
        write_textgrid,
    )

    if not args.text.strip():
        raise UsageError("nothing to say: the text is empty")
    words = None
    if args.audio:
        al = Aligner().align(load_audio(args.audio), 16000, args.text)
        phones, words = al.phones, al.words
    else:
        model = DurationModel.load(args.durations) if args.durations else None
        phones = text_to_phones(args.text, rate=args.rate, durations=model)
    if args.textgrid:
        write_textgrid(args.textgrid, words or [], phones)
    if args.json:
        print(json.dumps([[p, round(a, 4), round(b, 4)] for p, a, b in phones]))
    else:
        for p, a, b in phones:
            print(f"{a:8.3f} {b:8.3f}  {p}")
    return 0


def _pronounce(args) -> int:
    from vsynth.speech import Lexicon, normalise_text

    lex = Lexicon(g2p=not args.no_g2p)
    toks = normalise_text(" ".join(args.words))
    lex.transcribe(toks)  # one error listing every unknown word when g2p is off
    for t in toks:
        mark = "" if lex.known(t) else "  (letter-to-sound)"
        for pron in lex.pronunciations(t, stress=True):
            print(f"{t}\t{' '.join(pron)}{mark}")
    return 0


def _load_dir(folder: Path):
    from vsynth.errors import SpeechError
    from vsynth.speech import read_textgrid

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


def _inventory(args) -> int:
    from vsynth.npzfile import atomic_write_bytes
    from vsynth.speech import format_inventory, phone_inventory

    utts = _load_dir(Path(args.folder))
    inv = phone_inventory(p for _, _, p in utts)
    print(format_inventory(inv, top=args.top))
    if args.json:
        atomic_write_bytes(args.json, json.dumps(inv, indent=1).encode())
    return 0


def _durations(args) -> int:
    from vsynth.speech import default_lexicon, evaluate_durations, fit_corpus

    utts = _load_dir(Path(args.folder))
    lex = default_lexicon()
    if args.holdout and args.holdout > 1:
        test = [(w, p) for i, (_, w, p) in enumerate(utts) if i % args.holdout == 0]
        train = [(w, p) for i, (_, w, p) in enumerate(utts) if i % args.holdout != 0]
        model = fit_corpus(train, lex, ridge=args.ridge)
        res = evaluate_durations(model, train, test, lex)
        res.update(n_train_clips=len(train), n_test_clips=len(test))
        print(json.dumps(res))
    model = fit_corpus([(w, p) for _, w, p in utts], lex, ridge=args.ridge)
    model.info["source"] = args.source or Path(args.folder).resolve().name
    model.info["n_clips"] = len(utts)
    if args.output:
        model.save(args.output)
    return 0
