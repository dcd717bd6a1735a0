"""Text as a person reads it aloud: numbers, abbreviations and symbols spelled in words.

:func:`spoken_text` rewrites what a voice would otherwise read digit by digit or letter by
letter, and keeps the rest (words, case, punctuation: the voice's prosody follows it):

- titles and abbreviations: ``Dr. Smith`` doctor Smith (``Elm Dr.`` Elm Drive), ``Mr.``,
  ``Mrs.``, ``Ms.``, ``Prof.``, ``St.`` (Saint before a name, Street after one), ``Jr.``,
  ``e.g.``, ``i.e.``, ``etc.``, ``vs.``, ``No. 5``; the full stop stays when it also ends
  the sentence;
- numbers: ``3.5`` three point five, ``1,250`` one thousand two hundred and fifty,
  ``-4`` minus four, ``2nd`` second, ``50%`` fifty percent, ``1/2`` one half, ``1990s``
  nineteen nineties, ``1990-1995`` nineteen ninety to nineteen ninety-five;
- years (four digits, 1100-1999 and 2010-2099): ``2026`` twenty twenty-six, ``1905``
  nineteen oh five; other four-digit numbers as numbers (``2005`` two thousand and five);
- money and times: ``$3.50`` three dollars and fifty cents, ``£5 million`` five million
  pounds, ``9:30`` nine thirty, ``10:00 a.m.`` ten o'clock ay em;
- symbols: ``&`` and, ``+`` plus, ``=`` equals, ``@`` at, ``#5`` number five; a few units
  after a number (``5 km`` five kilometres, ``60 mph``).

Numbers use :func:`vsynth.speech.text.number_to_words` (the words the lexicon path uses).
"""

from __future__ import annotations

import re

from vsynth.speech.text import number_to_words, year_to_words

__all__ = ["spoken_text", "say_number"]

_TENS = ("twenty", "thirty", "forty", "fifty", "sixty", "seventy", "eighty", "ninety")
_UNITS = ("one", "two", "three", "four", "five", "six", "seven", "eight", "nine", "first",
          "second", "third", "fourth", "fifth", "sixth", "seventh", "eighth", "ninth")
_DIGITS = ("zero", "one", "two", "three", "four", "five", "six", "seven", "eight", "nine")


def _join(words: list[str]) -> str:
    """Words as written: ``twenty six`` -> ``twenty-six``."""
    out: list[str] = []
    for w in words:
        if out and out[-1] in _TENS and w in _UNITS:
            out[-1] += "-" + w
        else:
            out.append(w)
    return " ".join(out)


def _is_year(n: int) -> bool:
    return 1100 <= n <= 1999 or 2010 <= n <= 2099


def say_number(digits: str, ordinal: bool = False, year_ok: bool = True) -> str:
    """``"2026"`` -> ``"twenty twenty-six"``, ``"1,250"`` -> ``"one thousand two hundred and
    fifty"``; ``ordinal`` for ``2nd``; ``year_ok=False`` reads four digits as a number."""
    plain = digits.replace(",", "")
    n = int(plain)
    if year_ok and not ordinal and "," not in digits and len(plain) == 4 and _is_year(n):
        return _join(year_to_words(n))
    if len(plain) > 1 and plain.startswith("0"):  # 007, a code: digit by digit
        return " ".join(_DIGITS[int(d)] for d in plain)
    return _join(number_to_words(n, ordinal=ordinal))


def _plural(word: str) -> str:
    """Plural of a number word: ``ninety`` -> ``nineties``, ``six`` -> ``sixes``."""
    if word.endswith("y"):
        return word[:-1] + "ies"
    return word + ("es" if word.endswith(("x", "s")) else "s")


_FRACTIONS = {2: ("half", "halves"), 4: ("quarter", "quarters")}


def _fraction(num: int, den: int) -> str:
    if den in _FRACTIONS:
        name = _FRACTIONS[den][num != 1]
    else:
        name = _join(number_to_words(den, ordinal=True)) + ("s" if num != 1 else "")
    return f"{say_number(str(num), year_ok=False)} {name}"


_CURRENCY = {"$": ("dollar", "dollars", "cent", "cents"), "£": ("pound", "pounds", "penny",
                                                                "pence"),
             "€": ("euro", "euros", "cent", "cents")}


def _money(sym: str, whole: str, cents: str | None, scale: str | None) -> str:
    one, many, cent, cents_name = _CURRENCY[sym]
    if scale:  # $5 million, $2.5 billion
        amount = whole + (f".{cents}" if cents else "")
        return f"{_decimal(amount)} {scale} {many}"
    n = int(whole.replace(",", ""))
    c = int(cents.ljust(2, "0")[:2]) if cents else 0
    parts = []
    if n or not c:
        parts.append(f"{say_number(whole, year_ok=False)} {one if n == 1 else many}")
    if c:
        parts.append(f"{say_number(str(c), year_ok=False)} {cent if c == 1 else cents_name}")
    return " and ".join(parts)


def _decimal(s: str) -> str:
    whole, _, frac = s.partition(".")
    out = say_number(whole or "0", year_ok=False)
    return out + (" point " + " ".join(_DIGITS[int(d)] for d in frac) if frac else "")


def _time(h: str, m: str, suffix: str | None) -> str:
    hour = say_number(h, year_ok=False)
    mins = int(m)
    if mins == 0:
        out = f"{hour} o'clock" if not suffix else hour
    elif mins < 10:
        out = f"{hour} oh {say_number(str(mins))}"
    else:
        out = f"{hour} {say_number(m)}"
    if suffix:
        out += " ay em" if suffix[0].lower() == "a" else " pee em"
    return out


def _time_at(text: str, m: re.Match) -> str:
    """A time, keeping the full stop of a final ``a.m.`` that also ends the sentence."""
    hh, mm, ampm = ((m.group("hh"), m.group("mm"), m.group("ampm")) if m.group("time")
                    else (m.group("h12"), "00", m.group("hampm")))
    stop = "." if ampm and ampm.endswith(".") and _ends_sentence(text, m.end()) else ""
    return _time(hh, mm, ampm) + stop


_UNIT_WORDS = {"km": "kilometres", "kg": "kilograms", "cm": "centimetres",
               "mm": "millimetres", "mph": "miles per hour", "km/h": "kilometres per hour",
               "lb": "pounds", "lbs": "pounds", "ft": "feet", "kHz": "kilohertz",
               "Hz": "hertz", "GB": "gigabytes", "MB": "megabytes"}
_UNIT_ONE = {"kilometres": "kilometre", "kilograms": "kilogram", "centimetres": "centimetre",
             "millimetres": "millimetre", "pounds": "pound", "feet": "foot",
             "gigabytes": "gigabyte", "megabytes": "megabyte"}

_TITLES = {"mr": "Mister", "mrs": "Missus", "ms": "Miz", "prof": "Professor",
           "jr": "Junior", "sr": "Senior", "mt": "Mount", "gen": "General", "capt": "Captain",
           "sgt": "Sergeant", "rev": "Reverend", "gov": "Governor", "sen": "Senator"}
_AFTER_NAME = {"ave": "Avenue", "rd": "Road", "blvd": "Boulevard", "ln": "Lane"}
_LATIN = {"e.g.": "for example", "i.e.": "that is", "etc.": "et cetera", "vs.": "versus",
          "approx.": "approximately", "cf.": "compare"}

_NUM = r"\d{1,3}(?:,\d{3})+|\d+"
_PATTERN = re.compile(
    r"(?P<latin>\b(?:e\.g|i\.e|etc|vs|approx|cf)\.)"
    r"|(?P<abbr>\b(?:Dr|St|Mrs|Mr|Ms|Prof|Jr|Sr|Mt|Gen|Capt|Sgt|Rev|Gov|Sen|Ave|Rd|Blvd|Ln)\.)"
    r"|(?P<numero>\bNo\.|#)(?=\s?\d)"
    rf"|(?P<money>[$£€])(?P<mwhole>{_NUM})(?:\.(?P<mcents>\d+))?"
    r"(?:\s(?P<mscale>thousand|million|billion|trillion)\b)?"
    r"|(?P<time>\b(?P<hh>[01]?\d|2[0-3]):(?P<mm>[0-5]\d)(?!\d)"
    r"(?:\s?(?P<ampm>[ap]\.?m\.?)(?![a-z]))?)"
    r"|(?P<hour>\b(?P<h12>1[0-2]|0?[1-9])\s?(?P<hampm>[ap]\.m\.|[ap]m\b))"
    rf"|(?P<range>\b(?P<r1>{_NUM})[-–](?P<r2>{_NUM})\b)"
    r"|(?P<frac>\b(?P<fn>\d{1,2})/(?P<fd>\d{1,2})\b)"
    r"|(?P<decade>(?:\b(?P<century>1[1-9]|20)|'|\b)(?P<dec>\d0)s\b)"
    rf"|(?P<ordinal>\b(?P<odigits>{_NUM})(?:st|nd|rd|th)\b)"
    rf"|(?P<number>(?P<minus>(?<![\w.])-)?(?<![\w.])(?P<ndigits>{_NUM})(?:\.(?P<nfrac>\d+))?"
    r"(?P<pct>\s?%)?(?:\s?(?P<unit>km/h|km|kg|cm|mm|mph|lbs|lb|ft|kHz|Hz|GB|MB)\b)?)"
    r"|(?P<sym>[&+=@])")


def _ends_sentence(text: str, end: int) -> bool:
    """True if an abbreviation's full stop at ``end`` also ends a sentence: nothing but
    space follows, or space and a capital letter."""
    rest = text[end:]
    return not rest.strip() or bool(re.match(r"\s+[A-Z]", rest))


#: Capitalised words that start a sentence rather than follow a title (``Elm Dr. He ...``).
_SENTENCE_STARTS = frozenset("A An The He She It I We You They This That There These Those "
                             "My Our His Her Its Their But And So Then".split())


def _abbreviation(text: str, m: re.Match) -> str:
    word = m.group("abbr")[:-1]
    key = word.lower()
    after = text[m.end():]
    before = text[:m.start()]
    nxt = re.match(r"\s+([A-Z][\w']*)", after)
    name_follows = bool(nxt) and nxt.group(1) not in _SENTENCE_STARTS
    name_before = bool(re.search(r"[A-Z][a-z]+\s+$", before))
    stop = "." if _ends_sentence(text, m.end()) and not name_follows else ""
    if key in ("dr", "st"):
        if name_follows or not name_before:
            return {"dr": "Doctor", "st": "Saint"}[key]
        return {"dr": "Drive", "st": "Street"}[key] + stop
    if key in _AFTER_NAME:
        return _AFTER_NAME[key] + stop
    return _TITLES[key] + ("" if name_follows else stop)


def _replace(text: str, m: re.Match) -> str:
    g = m.group
    if g("latin"):
        stop = "." if g("latin") == "etc." and _ends_sentence(text, m.end()) else ""
        return _LATIN[g("latin")] + stop
    if g("abbr"):
        return _abbreviation(text, m)
    if g("numero"):
        return "number "
    if g("money"):
        return _money(g("money"), g("mwhole"), g("mcents"), g("mscale"))
    if g("time") or g("hour"):
        return _time_at(text, m)
    if g("range"):
        return f"{say_number(g('r1'))} to {say_number(g('r2'))}"
    if g("frac"):
        return _fraction(int(g("fn")), int(g("fd")))
    if g("decade"):
        words = number_to_words(int(g("dec")))
        words[-1] = _plural(words[-1])
        century = g("century")
        return _join((number_to_words(int(century)) if century else []) + words)
    if g("ordinal"):
        return say_number(g("odigits"), ordinal=True)
    if g("number"):
        frac = g("nfrac")
        out = (_decimal(f"{g('ndigits')}.{frac}") if frac
               else say_number(g("ndigits"), year_ok=not (g("pct") or g("unit"))))
        if g("minus"):
            out = "minus " + out
        if g("pct"):
            out += " percent"
        if g("unit"):
            unit = _UNIT_WORDS[g("unit")]
            if g("ndigits") == "1" and not frac:
                unit = _UNIT_ONE.get(unit, unit)
            out += " " + unit
        return out
    return {"&": " and ", "+": " plus ", "=": " equals ", "@": " at "}[g("sym")]


def spoken_text(text: str) -> str:
    """``text`` with its numbers, abbreviations and symbols written as they are said.

    Examples
    --------
    >>> spoken_text("Dr. Lee paid $3.50 on 2 May 2026, at 9:30.")
    'Doctor Lee paid three dollars and fifty cents on two May twenty twenty-six, at nine thirty.'
    """
    out = _PATTERN.sub(lambda m: _replace(text, m), text)
    return re.sub(r"[ \t]{2,}", " ", out).strip()
