"""What a prompt asks for, read from its direction phrases, markers and object phrases.

A prompt is cut into items, in order: direction groups ("behind", "to the left of", "behind and
to the left of", "back left"), markers (ordinals, "leftmost", "closest to me", "next to",
"between", "and", "shelf", "whole", "it", "other", "too") and object phrases (from the trained
parse or the fallback's runs, see ``anchor.py``). A small grammar over the items then finds

* the region: the direction group that takes an object ("behind the ...") and is not itself a
  relation of an object ("the bottle *left of* the mug"); or "between A and B"; or a part of
  the shelf ("the back left corner of the shelf", "the whole shelf");
* the referring expression of each anchor (``Ref``): its object words, a spatial selector
  among look-alikes ("the left ...", "the second ... from the left", "... closest to me"), a
  relation to another object ("... next to / left of the mug"), or a pronoun ("it", "the
  other one") that a follow-up prompt resolves against the previous request.

Both backends share this grammar; they differ only in how object phrases are cut.
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

from lgas_jax._src.language import lexicon as lx


@dataclasses.dataclass(frozen=True)
class Ref:
    """A referring expression. words: lower-case singular object words ("blue", "bottle");
    text: as written; select: (direction, rank) among the objects that fit the words, rank 0
    the furthest that way ("the leftmost" = ("left", 0), "the second from the right" =
    ("right", 1), "closest to me" = ("front", 0)); relation: (relation, Ref) with relation
    "near", "far" or a direction name ("the bottle left of the mug"); pronoun: "it" (the
    previous anchor) or "other" (a look-alike of it)."""

    words: tuple[str, ...] = ()
    text: str = ""
    select: tuple = ()
    relation: tuple = ()
    pronoun: str = ""


class Item(NamedTuple):
    """One item of a prompt: kind, token span [a, b) and its data (direction names, ...)."""

    kind: str
    a: int
    b: int
    data: tuple = ()


class Reading(NamedTuple):
    """The structure of a prompt: kind 'object' | 'between' | 'shelf' | 'same' (no region
    word: a follow-up that keeps the previous region); directions; refs; additive ("too")."""

    kind: str
    directions: tuple
    refs: tuple
    additive: bool
    side_word: str  # a side word without a side ("beside", "to the side of"), for the error


# ---- markers ------------------------------------------------------------------------------------
def find_markers(norms, taken: set, dir_starts: dict) -> list[Item]:
    """Markers among the tokens no direction phrase claimed. dir_starts: start -> index of
    the direction item starting there (for "closest to the front", "furthest to the left")."""
    out, i, n = [], 0, len(norms)
    while i < n:
        if i in taken:
            i += 1
            continue
        w, nxt = norms[i], norms[i + 1] if i + 1 < n else ""
        prev = norms[i - 1] if i else ""
        if w in lx.SUPERLATIVE_DIRECTIONS:
            out.append(Item("sel", i, i + 1, (lx.SUPERLATIVE_DIRECTIONS[w],)))
        elif w in lx.MIDDLE_WORDS:
            a = i - 2 if i > 1 and norms[i - 2] in ("in", "at") and prev == "the" else i
            out.append(Item("sel", a, i + 1, ("middle",)))  # "the middle can", "in the middle"
        elif (w in lx.NEAREST or w in lx.FARTHEST) and prev == "the" and i + 1 not in dir_starts \
                and nxt not in ("to", "from", "away") and nxt not in lx.VIEWER_WORDS:
            out.append(Item("sel", i, i + 1, ("behind" if w in lx.FARTHEST else "front",)))
        elif w in lx.NEAREST or w in lx.FARTHEST:
            j = i + 1
            if j in dir_starts:  # "closest to the front", "furthest to the left"
                out.append(Item("sup", i, j, (w in lx.FARTHEST,)))
                i = j
                continue
            while j < n and j not in taken and norms[j] in ("to", "from", "away", "the"):
                j += 1
            if j < n and j not in taken and norms[j] in lx.VIEWER_WORDS:
                d = "behind" if w in lx.FARTHEST else "front"
                out.append(Item("sel", i, j + 1, (d,)))
                i = j + 1
                continue
            k = i + 1 + (nxt in ("to", "from") or (nxt == "away" and norms[i + 2: i + 3]
                                                   == ["from"]) * 2)
            out.append(Item("near" if w in lx.NEAREST else "far", i, k))
            i = k
            continue
        elif (w, nxt) in lx.NEAR_WORDS or (w,) in lx.NEAR_WORDS:
            k = i + 1 + ((w, nxt) in lx.NEAR_WORDS)
            j = k + (k < n and norms[k] == "the")
            if j < n and j not in taken and norms[j] in lx.VIEWER_WORDS:  # "near me"
                out.append(Item("sel", i, j + 1, ("front",)))
                i = j + 1
            else:
                out.append(Item("near", i, k))
                i = k
            continue
        elif w in lx.ORDINALS:
            out.append(Item("ord", i, i + 1, (lx.ORDINALS[w],)))
        elif w in lx.BETWEEN_WORDS:
            a = i - 1 if i > 0 and norms[i - 1] == "in" and i - 1 not in taken else i
            out.append(Item("between", a, i + 1))
        elif w in ("and", "&", "plus") and not (w == "plus" and i == n - 1):
            out.append(Item("and", i, i + 1))
        elif w in lx.SHELF_NOUNS or w == "shelf's":
            out.append(Item("shelf", i, i + 1))
        elif w in lx.WHOLE_WORDS:
            out.append(Item("whole", i, i + 1))
        elif w in ("it", "its", "it's"):
            out.append(Item("it", i, i + 1))
        elif w in ("other", "another"):
            out.append(Item("other", i, i + 1))
        elif w in lx.ADDITIVE_WORDS or (w, nxt) == ("as", "well"):
            out.append(Item("too", i, i + 1 + (w == "as")))
            i += 1 + (w == "as")
            continue
        elif w == "side" and nxt in ("of", "from") and i > 0 and norms[i - 1] == "the":
            out.append(Item("side", i, i + 2))  # "to the side of": which side?
            i += 2
            continue
        i += 1
    return out


# ---- the grammar --------------------------------------------------------------------------------
_SKIP_CLASSES = ("det", "mod")


class Grammar:
    """Reads the items of one prompt. toks/cls: tokens and their classes (anchor.classes);
    items: direction groups ('dir', data = (names, takes_object, possessive, from_form,
    region_noun)), markers and object phrases ('np', data = (token positions,))."""

    def __init__(self, toks, cls, items, vocab):
        self.toks, self.cls, self.items, self.vocab = toks, cls, items, vocab
        self.norms = [t.norm for t in toks]
        self.used: set[int] = set()  # items consumed by a referring expression

    # adjacency: only determiners, ignorable adjectives and fillers between two items, and
    # "of" after a selector or size word ("the leftmost of the cans", "the bigger of the two")
    def adjacent(self, p: int, q: int) -> bool:
        if q >= len(self.items) or p < 0:
            return False
        of_ok = self.items[p].kind in ("sel", "ord") or self.size_only(self.items[p])
        for j in range(self.items[p].b, self.items[q].a):
            if not (self.cls[j] in _SKIP_CLASSES or self.norms[j] in lx.FILLERS
                    or (of_ok and self.norms[j] == "of")):
                return False
        return True

    def size_only(self, it: Item) -> bool:
        """An object phrase of size words or "one" only ("the bigger", "the small one")."""
        return it.kind == "np" and all(w in lx.SIZE_WORDS or w in lx.GENERIC_HEADS
                                       for w in self.words(it))

    def words(self, it: Item) -> tuple[str, ...]:
        return tuple(lx.singular(self.toks[j].norm, self.vocab) for j in it.data[0]
                     if self.cls[j] in ("vocab", "word"))

    def text(self, a: int, b: int) -> str:
        return " ".join(self.toks[j].text for j in range(a, b))

    def ref_at(self, p: int, post: bool = True):
        """(Ref | 'shelf' | 'whole', next item index) for a referring expression starting at
        item p, or (None, p). post: read modifiers after the head (not for a relation's own
        reference, so "the can left of the box behind the mug" stays readable)."""
        items, q = self.items, p
        select, rank, other, start = None, 0, False, None
        while q < len(items) and items[q].kind in ("ord", "sel", "other", "dir"):
            it = items[q]
            if it.kind == "dir" and (it.data[1] or it.data[2] or it.data[3]):
                break  # "behind the ...": a region; "from the left": read after the head
            if not self.adjacent(q, q + 1):
                if it.kind == "ord" and q + 1 < len(items) and items[q + 1].kind == "dir" \
                        and items[q + 1].data[3]:
                    break  # "the second from the left" (no noun)
                return None, p
            start = it.a if start is None else start
            if it.kind == "ord":
                rank = it.data[0]
            elif it.kind == "sel":
                select = it.data[0]
            elif it.kind == "other":
                other = True
            else:
                select = it.data[0][0]
            q += 1
        if q >= len(items):
            return None, p
        it = items[q]
        if it.kind in ("shelf", "whole"):
            return ("whole" if it.kind == "whole" else "shelf"), q + 1
        if it.kind == "np":
            words, end = self.words(it), it.b
            if self.size_only(it) and q + 1 < len(items) and items[q + 1].kind == "np" \
                    and self.adjacent(q, q + 1):  # "the bigger of the two red cans"
                q += 1
                words, end = tuple(w for w in words if w not in lx.GENERIC_HEADS) + \
                    self.words(items[q]), items[q].b
            ref = Ref(words=words, text=self.text(it.a if start is None else start, end),
                      pronoun="other" if other else "")
            q += 1
        elif it.kind == "it":
            ref, q = Ref(text=self.toks[it.a].text, pronoun="it"), q + 1
        elif it.kind == "dir" and it.data[3] and start is not None:
            ref = Ref(words=("one",), text=self.text(start, it.a),
                      pronoun="other" if other else "")  # "the second from the left"
        elif other and start is not None:
            ref = Ref(words=("one",), text=self.text(start, it.a), pronoun="other")
        else:
            return None, p
        relation = ()
        while post and q < len(items) and self.adjacent(q - 1, q):
            it = items[q]
            if it.kind == "dir" and it.data[3]:  # "from the left" (with an ordinal)
                select = it.data[0][0]
            elif it.kind == "dir" and not it.data[1] and not it.data[2]:
                select = it.data[0][0]  # "on the left", "at the back"
            elif it.kind == "sel":
                select = it.data[0]  # "closest to me"
            elif it.kind == "ord" and q + 1 < len(items) and items[q + 1].kind == "dir" \
                    and items[q + 1].data[3]:
                rank = it.data[0]  # "the can second from the left"
            elif it.kind == "sup" and q + 1 < len(items) and items[q + 1].kind == "dir":
                select = items[q + 1].data[0][0]
                q += 1
            elif it.kind in ("near", "far") or (it.kind == "dir" and it.data[1]
                                                and len(it.data[0]) == 1):
                other_ref, r = self.ref_at(q + 1, post=False)
                if not isinstance(other_ref, Ref) or relation:
                    break
                name = it.kind if it.kind != "dir" else it.data[0][0]
                relation = (name, other_ref)
                q = r
                continue
            else:
                break
            q += 1
        if select is not None:
            ref = dataclasses.replace(ref, select=(select, rank))
        elif rank:
            ref = dataclasses.replace(ref, select=("left", rank))  # "the second can": from the left
        if relation:
            ref = dataclasses.replace(ref, relation=relation)
        self.used.update(range(p, q))
        return ref, q

    def ref_before(self, p: int):
        """The last referring expression before item p (an antecedent of "it"): read from the
        start, so "the can next to the mug ... behind it" is the can, not the mug."""
        found, q = None, 0
        while q < p:
            if self.items[q].kind in ("np", "ord", "sel", "other", "dir") and q not in self.used:
                ref, r = self.ref_at(q)
                if isinstance(ref, Ref) and r <= p:
                    found, q = ref, r
                    continue
            q += 1
        return found

    def ref_after(self, p: int):
        """The referring expression right after item p-1, else the first one later on."""
        for q in range(p, len(self.items)):
            if self.items[q].kind in ("np", "it", "shelf", "whole", "ord", "sel", "other",
                                      "dir"):
                ref, r = self.ref_at(q)
                if ref is not None:
                    return ref, r
        return None, p

    def read(self) -> Reading:
        items = self.items
        additive = any(it.kind == "too" for it in items) or (
            bool(items) and items[0].kind == "and" and items[0].a == 0)
        side_word = next((self.text(it.a, it.b) for it in items
                          if it.kind in ("side", "near")), "")
        # between A and B
        for p, it in enumerate(items):
            if it.kind != "between":
                continue
            a, q = self.ref_at(p + 1)
            if isinstance(a, Ref) and q < len(items) and items[q].kind == "and":
                b, _ = self.ref_at(q + 1)
                if isinstance(b, Ref):
                    return Reading("between", (), (a, b), additive, "")
            if isinstance(a, Ref):  # "between the two red cans": the pair the words fit
                return Reading("between", (), (a,), additive, "")
        regions = []  # (directions, ref) of each direction group that takes an object
        takers = [p for p, it in enumerate(items) if it.kind == "dir" and (it.data[1]
                                                                          or it.data[2])]
        # with more than one, a group right after an object relates it to another object
        # ("the can left of the mug ... behind it"): read with that object, not as the region
        relations = {p for p in takers if len(takers) > 1 and p > 0
                     and items[p - 1].kind == "np" and self.adjacent(p - 1, p)
                     and isinstance(self.ref_at(p + 1, post=False)[0], Ref)}
        self.used.clear()
        p = 0
        while p < len(items):
            it = items[p]
            if it.kind == "dir" and (it.data[1] or it.data[2]) and p not in self.used \
                    and p not in relations:
                if it.data[2]:  # "to its left": the anchor is "it"
                    ref, q = Ref(text="its", pronoun="it"), p + 1
                else:
                    ref, q = self.ref_after(p + 1)
                    if ref is None:  # "the red can; what is in front of it?" / "behind?"
                        ref, q = self.ref_before(p), p + 1
                if isinstance(ref, Ref) and ref.pronoun == "it":
                    ref = self.ref_before(p) or ref  # "the mug; what is behind it?"
                if isinstance(ref, Ref) and q + 1 < len(items) and items[q].kind == "and" \
                        and isinstance(self.ref_at(q + 1)[0], Ref):
                    return Reading("two_anchors", tuple(it.data[0]), (ref,), additive, "")
                regions.append((it.data[0], ref))
                p = max(q, p + 1)
                continue
            p += 1
        if regions:
            names = []
            for d, _ in regions:
                if tuple(d) not in names:
                    names.append(tuple(d))
            if len(names) > 1:
                return Reading("multiple", tuple(x for d in names for x in d), (), additive,
                               "")
            dirs, ref = regions[0]
            if ref in ("shelf", "whole"):
                return Reading("shelf", tuple(dirs), (), additive, "")
            return Reading("object", tuple(dirs), (ref,) if ref else (), additive, side_word)
        ref, _ = self.ref_after(0)
        ref = ref if isinstance(ref, Ref) else None
        # unattached direction groups without an object: a part of the shelf ("the back")
        loose = [it for p, it in enumerate(items) if it.kind == "dir" and p not in self.used
                 and not any(it.data[1:4])]
        has_shelf = any(it.kind in ("shelf", "whole") for it in items)
        if loose and (has_shelf or ref is None or any(it.data[4] for it in loose)):
            dirs = tuple(x for it in loose for x in it.data[0])
            return Reading("shelf", tuple(dict.fromkeys(dirs)), (), additive, "")
        if has_shelf and ref is None:
            return Reading("shelf", (), (), additive, "")
        return Reading("same", (), (ref,) if ref else (), additive, side_word)
