"""Text normalisation: raw text to lower-case lexicon tokens.

Case is folded, punctuation dropped (apostrophes inside words kept), numbers spelled out
(cardinals, ordinals such as ``2nd``, decimals, ``%``, currency ``$``/``£``, four-digit
numbers from 1100 to 1999 and 2010 to 2099 read as years), ``&`` read "and", and letters
spelled as letter names. A lone ``a`` is the article, except in a GRID sentence
(``command colour preposition letter digit adverb``), where the fourth word is a letter.
Letter names are returned as tokens of the form ``"b."`` so the lexicon can tell the
letter ``a.`` (EY) from the article ``a`` (AH).

Text is first Unicode-normalised (NFKD, accents stripped, ligatures and letters such as
``ß`` and ``æ`` spelled in ASCII), so ``héllo`` is the word ``hello``. Whatever is then
neither letters a-z nor a number (other scripts, emoji, symbols) cannot be pronounced: it
is dropped, and one warning lists it.
"""

from __future__ import annotations

import logging
import re
import unicodedata

__all__ = ["normalise_text", "number_to_words", "year_to_words", "GRID_WORDS",
           "is_grid_sentence", "split_sentences", "fold_to_ascii", "unpronounceable"]

log = logging.getLogger(__name__)

_ONES = ["zero", "one", "two", "three", "four", "five", "six", "seven", "eight", "nine",
         "ten", "eleven", "twelve", "thirteen", "fourteen", "fifteen", "sixteen",
         "seventeen", "eighteen", "nineteen"]
_TENS = ["", "", "twenty", "thirty", "forty", "fifty", "sixty", "seventy", "eighty",
         "ninety"]
_SCALES = [(10**12, "trillion"), (10**9, "billion"), (10**6, "million"), (1000, "thousand")]
_ORD = {"one": "first", "two": "second", "three": "third", "five": "fifth",
        "eight": "eighth", "nine": "ninth", "twelve": "twelfth"}

#: The GRID grammar: command, colour, preposition, letter, digit, adverb.
GRID_WORDS: dict[str, frozenset[str]] = {
    "command": frozenset(["bin", "lay", "place", "set"]),
    "colour": frozenset(["blue", "green", "red", "white"]),
    "preposition": frozenset(["at", "by", "in", "with"]),
    "letter": frozenset("abcdefghijklmnopqrstuvxyz"),
    "digit": frozenset(_ONES[:10]),
    "adverb": frozenset(["again", "now", "please", "soon"]),
}


def _below_1000(n: int) -> list[str]:
    out: list[str] = []
    if n >= 100:
        out += [_ONES[n // 100], "hundred"]
        n %= 100
        if n:
            out.append("and")
    if n >= 20:
        out.append(_TENS[n // 10])
        if n % 10:
            out.append(_ONES[n % 10])
    elif n or not out:
        out.append(_ONES[n])
    return out


def number_to_words(n: int, ordinal: bool = False) -> list[str]:
    """Spell a non-negative integer in (British) English words.

    Examples
    --------
    >>> number_to_words(2026)
    ['two', 'thousand', 'and', 'twenty', 'six']
    >>> number_to_words(3, ordinal=True)
    ['third']
    """
    if n < 0:
        return ["minus"] + number_to_words(-n, ordinal)
    if n >= 10**15:
        words = [w for d in str(n) for w in number_to_words(int(d))]
    else:
        words = []
        rest = n
        for value, name in _SCALES:
            if rest >= value:
                words += _below_1000(rest // value) + [name]
                rest %= value
        if rest or not words:
            if words and rest < 100:
                words.append("and")
            words += _below_1000(rest)
    if ordinal:
        last = words[-1]
        if last in _ORD:
            words[-1] = _ORD[last]
        elif last.endswith("y"):
            words[-1] = last[:-1] + "ieth"
        else:
            words[-1] = last + "th"
    return words


def year_to_words(n: int) -> list[str]:
    """Read a year: 1984 -> nineteen eighty four, 1900 -> nineteen hundred,
    1905 -> nineteen oh five, 2021 -> twenty twenty one."""
    hi, lo = divmod(n, 100)
    if lo == 0:
        return number_to_words(hi) + ["hundred"]
    return number_to_words(hi) + (["oh"] if lo < 10 else []) + number_to_words(lo)


def is_grid_sentence(tokens: list[str]) -> bool:
    """True if six tokens follow the GRID grammar (letter in fourth place)."""
    if len(tokens) != 6:
        return False
    return all(t in GRID_WORDS[k] for t, k in zip(tokens, GRID_WORDS, strict=True))


_CHUNK = re.compile(r"[$£€]?\d[\d,]*(?:\.\d+)?(?:st|nd|rd|th|%)?|[A-Za-z]+(?:'[A-Za-z]+)*")
_CURRENCY = {"$": ("dollar", "dollars"), "£": ("pound", "pounds"), "€": ("euro", "euros")}


def _number_token(tok: str) -> list[str]:
    cur = None
    if tok[0] in _CURRENCY:
        cur, tok = tok[0], tok[1:]
    pct = tok.endswith("%")
    tok = tok.rstrip("%")
    m = re.fullmatch(r"([\d,]+)(?:\.(\d+))?(st|nd|rd|th)?", tok)
    if not m:
        return [w for ch in tok if ch.isdigit() for w in number_to_words(int(ch))]
    whole = int(m.group(1).replace(",", "")) if m.group(1).replace(",", "") else 0
    frac = m.group(2)
    if (re.fullmatch(r"\d{4}", tok) and not cur and not pct
            and (1100 <= whole <= 1999 or 2010 <= whole <= 2099)):
        return year_to_words(whole)
    words = number_to_words(whole, ordinal=bool(m.group(3)) and not frac)
    if frac:
        words += ["point"] + [_ONES[int(d)] for d in frac]
    if pct:
        words.append("percent")
    if cur:
        words.append(_CURRENCY[cur][0 if whole == 1 and not frac else 1])
    return words


# Latin letters that NFKD does not decompose into ASCII, and symbols read as words.
_FOLD = str.maketrans({"ß": "ss", "æ": "ae", "Æ": "AE", "œ": "oe", "Œ": "OE", "ø": "o",
                       "Ø": "O", "ł": "l", "Ł": "L", "đ": "d", "Đ": "D", "ð": "d", "Ð": "D",
                       "þ": "th", "Þ": "Th", "ı": "i", "\u2019": "'", "\u2018": "'",
                       "½": " and a half", "¼": " and a quarter", "¾": " and three quarters",
                       "\u2044": " over ", "+": " plus ", "=": " equals ", "@": " at "})


def fold_to_ascii(text: str) -> str:
    """NFKD-normalise ``text`` and strip accents: ``"Dvořák, ﬁancé"`` -> ``"Dvorak, fiance"``.

    Characters with no ASCII spelling (other scripts, emoji) are kept as they are.
    """
    text = unicodedata.normalize("NFKD", text.translate(_FOLD)).translate(_FOLD)  # ⅔: 2⁄3
    return "".join(ch for ch in text if not unicodedata.combining(ch))


def unpronounceable(text: str) -> list[str]:
    """The pieces of (ASCII-folded) ``text`` that :func:`normalise_text` drops: runs of
    letters, digits or symbols outside the words and numbers it reads, e.g. ``["世界",
    "🙂"]`` for ``"hello 世界 🙂"``. Punctuation is not listed."""
    rest = _CHUNK.sub(" ", text.replace("&", " "))
    out = []
    for piece in rest.split():
        if any(unicodedata.category(ch)[0] in "LNS" for ch in piece):
            out.append(piece.strip("".join(ch for ch in piece
                                           if unicodedata.category(ch)[0] == "P")) or piece)
    return out


def split_sentences(text: str) -> list[str]:
    """Split text at sentence punctuation (``. ! ? ;``) followed by space."""
    parts = re.split(r"(?<=[.!?;])\s+", text.strip())
    return [p for p in parts if p]


def normalise_text(text: str, grid: bool | None = None) -> list[str]:
    """Turn text into lexicon tokens.

    Parameters
    ----------
    text : str
        Free text, e.g. ``"Bin blue at F2 now!"``.
    grid : bool, optional
        Treat the text as a GRID sentence (fourth word a letter). By default it is detected
        from the grammar.

    Returns
    -------
    list of str
        Lower-case words; letter names as ``"f."``. ``"Bin blue at F2 now!"`` gives
        ``['bin', 'blue', 'at', 'f.', 'two', 'now']``.
    """
    text = fold_to_ascii(text)
    dropped = unpronounceable(text)
    if dropped:
        log.warning("dropped %d word%s that %s no English letters or numbers: %s",
                    len(dropped), "s" if len(dropped) > 1 else "",
                    "have" if len(dropped) > 1 else "has", " ".join(dropped))
    tokens: list[str] = []
    for m in _CHUNK.finditer(text.replace("&", " and ")):
        tok = m.group(0)
        if tok[0].isdigit() or tok[0] in _CURRENCY:
            tokens += _number_token(tok)
        else:
            tokens.append(tok.lower())
    if grid is None:
        grid = is_grid_sentence(tokens)
    out = []
    for i, tok in enumerate(tokens):
        if len(tok) == 1 and tok.isalpha():
            if grid and i == 3:
                out.append(tok + ".")
            elif tok in ("a", "i"):
                out.append(tok)
            else:
                out.append(tok + ".")
        else:
            out.append(tok)
    return out
