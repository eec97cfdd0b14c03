"""Text in, :class:`~mscript.syntax.ast.Script` out (or a ScriptError).

The only module that imports lark. The grammar is ``grammar/motion.lark``
(LALR(1)); the LALR tables are cached by lark between processes, so a cold
``mscript check`` stays light.
"""

from __future__ import annotations

import dataclasses
import re
from functools import lru_cache

from lark import Lark, Token, Transformer, v_args
from lark.exceptions import (
    LarkError,
    UnexpectedCharacters,
    UnexpectedEOF,
    UnexpectedInput,
    UnexpectedToken,
    VisitError,
)
from lark.indenter import DedentError, Indenter

from mscript.errors import Diagnostic, ScriptError, Span, register_source
from mscript.resources import grammar_path
from mscript.syntax import ast as A

__all__ = ["parse"]


class _MotionIndenter(Indenter):
    NL_type = "_NL"
    OPEN_PAREN_types: list[str] = []
    CLOSE_PAREN_types: list[str] = []
    INDENT_type = "_INDENT"
    DEDENT_type = "_DEDENT"
    tab_len = 8


@lru_cache(maxsize=1)
def _parser() -> Lark:
    return Lark(
        grammar_path().read_text(encoding="utf-8"),
        parser="lalr",
        lexer="contextual",
        postlex=_MotionIndenter(),
        propagate_positions=True,
        maybe_placeholders=False,
        cache=True,
    )


_NUMBER_RE = re.compile(r"([+-]?(?:\d+(?:\.\d+)?|\.\d+))([A-Za-z]+|%)?")

# What the user sees for each terminal lark may expect.
_FRIENDLY = {
    "NAME": "a name",
    "NUMBER": "a number",
    "STRING": 'a file name in double quotes ("...")',
    "_NL": "the end of the line",
    "_INDENT": "an indented block",
    "_DEDENT": "the end of the block",
    "$END": "the end of the file",
    "BEHAVIOUR": "'behaviour'",
    "COLON": "':'",
    "COMMA": "','",
    "EQUAL": "'='",
    "__ANON_0": "'..'",
}


def _span(file: str, meta_or_tok) -> Span:
    line = getattr(meta_or_tok, "line", None) or 1
    col = getattr(meta_or_tok, "column", None) or 1
    end_line = getattr(meta_or_tok, "end_line", None) or line
    end_col = getattr(meta_or_tok, "end_column", None) or col + 1
    return Span(file, line, col, end_line, end_col)


class _ToAst(Transformer):
    """Parse tree to AST nodes (without comments; see ``_attach_comments``)."""

    def __init__(self, file: str, lines: list[str], comments: dict[int, tuple[int, str]]) -> None:
        super().__init__()
        self.file = file
        self.lines = lines
        self.comments = comments

    def _mspan(self, meta) -> Span:
        """The span of a rule, without the newline, indentation and comments
        that the grammar's ``_NL`` makes part of it."""
        raw = _span(self.file, meta)
        line, col = raw.end_line, raw.end_column
        while line > raw.line or (line == raw.line and col > raw.column):
            src = self.lines[line - 1] if 0 < line <= len(self.lines) else ""
            limit = min(col - 1, len(src))
            if line in self.comments:
                limit = min(limit, self.comments[line][0] - 1)
            head = src[:limit].rstrip()
            if line == raw.line:
                head_len = max(len(head), raw.column)
                return Span(self.file, raw.line, raw.column, line, head_len + 1)
            if head.strip():
                return Span(self.file, raw.line, raw.column, line, len(head) + 1)
            line -= 1
            col = 10**9
        return Span(self.file, raw.line, raw.column, raw.line, raw.column + 1)

    # -- leaves
    def _ident(self, tok: Token) -> A.Ident:
        span = _span(self.file, tok)
        if str(tok) in A.KEYWORDS:
            raise ScriptError(
                f"'{tok}' is a keyword and cannot be used as a name",
                span,
                f"choose another name, e.g. '{tok}_1'",
            )
        return A.Ident(str(tok), span)

    def _str(self, tok: Token) -> A.Str:
        return A.Str(str(tok)[1:-1], _span(self.file, tok))

    def _qty(self, tok: Token) -> A.Quantity:
        m = _NUMBER_RE.fullmatch(str(tok))
        assert m is not None  # the grammar's NUMBER guarantees it
        return A.Quantity(float(m.group(1)), m.group(2), m.group(1), _span(self.file, tok))

    # -- statements
    @v_args(meta=True)
    def start(self, meta, children):
        return tuple(children)

    @v_args(meta=True)
    def robot_builtin(self, meta, c):
        return A.RobotBuiltin(self._ident(c[0]), span=self._mspan(meta))

    @v_args(meta=True)
    def robot_urdf(self, meta, c):
        return A.RobotUrdf(self._str(c[0]), self._str(c[1]), span=self._mspan(meta))

    @v_args(meta=True)
    def use_stmt(self, meta, c):
        return A.Use(self._str(c[0]), span=self._mspan(meta))

    @v_args(meta=True)
    def action_stmt(self, meta, c):
        name, source, *rest = c
        limbs = trim = None
        transforms = []
        for item in rest:
            if isinstance(item, A.Limbs):
                limbs = item
            elif isinstance(item, A.Trim):
                trim = item
            else:
                transforms.append(item)
        return A.Action(self._ident(name), self._str(source), limbs, trim, tuple(transforms),
                        span=self._mspan(meta))

    @v_args(meta=True)
    def using(self, meta, c):
        return A.Limbs(tuple(str(t) for t in c), self._mspan(meta))

    @v_args(meta=True)
    def trim(self, meta, c):
        return A.Trim(self._qty(c[0]), self._qty(c[1]), self._mspan(meta))

    @v_args(meta=True)
    def alias_stmt(self, meta, c):
        return A.Alias(self._ident(c[0]), c[1], span=self._mspan(meta))

    @v_args(meta=True)
    def behaviour_stmt(self, meta, c):
        kw, name, *steps = c
        return A.Behaviour(self._ident(name), tuple(steps), spelling=str(kw),
                           span=self._mspan(meta))

    @v_args(meta=True)
    def scenario_stmt(self, meta, c):
        name, *steps = c
        return A.Scenario(self._ident(name), tuple(steps), span=self._mspan(meta))

    @v_args(meta=True)
    def stochastic_stmt(self, meta, c):
        name, duration, *items = c
        return A.Stochastic(self._ident(name), self._qty(duration), tuple(items),
                            span=self._mspan(meta))

    @v_args(meta=True)
    def learn_item(self, meta, c):
        return A.LearnItem(tuple(c), span=self._mspan(meta))

    @v_args(meta=True)
    def file_source(self, meta, c):
        return A.FileSource(self._str(c[0]), self._mspan(meta))

    @v_args(meta=True)
    def motion_source(self, meta, c):
        return A.MotionSource(c[0], self._mspan(meta))

    @v_args(meta=True)
    def seed_item(self, meta, c):
        return A.SeedItem(self._qty(c[0]), span=self._mspan(meta))

    @v_args(meta=True)
    def vigilance_item(self, meta, c):
        return A.VigilanceItem(self._qty(c[0]), span=self._mspan(meta))

    @v_args(meta=True)
    def play_stmt(self, meta, c):
        return A.Play(c[0], span=self._mspan(meta))

    # -- steps and motions
    @v_args(meta=True)
    def motion_step(self, meta, c):
        return A.MotionStep(c[0], span=self._mspan(meta))

    @v_args(meta=True)
    def hold_step(self, meta, c):
        return A.HoldStep(self._qty(c[0]), span=self._mspan(meta))

    @v_args(meta=True)
    def together_step(self, meta, c):
        return A.TogetherStep(tuple(c), span=self._mspan(meta))

    @v_args(meta=True)
    def motion(self, meta, c):
        return A.Motion(self._ident(c[0]), tuple(c[1:]), self._mspan(meta))

    @v_args(meta=True)
    def rotate(self, meta, c):
        axis = self._ident(c[1]) if len(c) > 1 else None
        return A.Rotate(self._qty(c[0]), axis, self._mspan(meta))

    @v_args(meta=True)
    def scale(self, meta, c):
        return A.Scale(self._qty(c[0]), self._mspan(meta))

    @v_args(meta=True)
    def mirror(self, meta, c):
        return A.Mirror(self._mspan(meta))

    @v_args(meta=True)
    def speed(self, meta, c):
        return A.Speed(self._qty(c[0]), self._mspan(meta))

    @v_args(meta=True)
    def repeat(self, meta, c):
        return A.Repeat(self._qty(c[0]), self._mspan(meta))

    @v_args(meta=True)
    def reversed(self, meta, c):
        return A.Reversed(self._mspan(meta))

    @v_args(meta=True)
    def lasting(self, meta, c):
        return A.Lasting(self._qty(c[0]), self._mspan(meta))


# -- comments and blank lines -------------------------------------------------

def _scan_layout(text: str) -> tuple[dict[int, tuple[int, str]], set[int]]:
    """Comments by line (column, text) and the set of blank line numbers.

    A ``#`` inside a string is not a comment; strings cannot span lines.
    """
    comments: dict[int, tuple[int, str]] = {}
    blanks: set[int] = set()
    for no, line in enumerate(text.splitlines(), start=1):
        if not line.strip():
            blanks.add(no)
            continue
        in_str = False
        for col, ch in enumerate(line):
            if ch == '"':
                in_str = not in_str
            elif ch == "#" and not in_str:
                comments[no] = (col + 1, line[col:].rstrip())
                break
    return comments, blanks


def _header_line(node) -> int:
    return node.span.line if node.span else 0


def _last_line(node) -> int:
    """The last line of a node's own text (not its block's body)."""
    if isinstance(node, (A.Behaviour, A.Scenario, A.Stochastic, A.TogetherStep)):
        return node.span.line
    return node.span.end_line if node.span else 0


class _Attacher:
    """Gives each comment to the node it stands before or ends the line of."""

    def __init__(self, comments: dict[int, tuple[int, str]], blanks: set[int]) -> None:
        self.comments = comments
        self.blanks = blanks
        self.lines = sorted(comments)
        self.pos = 0

    def _take_before(self, line: int) -> tuple[str, ...]:
        out = []
        while self.pos < len(self.lines) and self.lines[self.pos] < line:
            out.append(self.comments[self.lines[self.pos]][1])
            self.pos += 1
        return tuple(out)

    def _take_trailing(self, node) -> str | None:
        last = _last_line(node)
        if self.pos < len(self.lines) and self.lines[self.pos] == last:
            col, text = self.comments[last]
            if node.span and col > node.span.column:
                self.pos += 1
                return text
        return None

    def _blank_before(self, line: int, n_comments: int) -> bool:
        # a blank line directly above the node or above its leading comments
        first = line - n_comments
        return (first - 1) in self.blanks

    def node(self, node, top: bool = False):
        before = self._take_before(_header_line(node))
        trailing = self._take_trailing(node)
        changes: dict = {"comments": before, "trailing": trailing}
        if top:
            changes["blank_before"] = self._blank_before(_header_line(node), len(before))
        if isinstance(node, (A.Behaviour, A.Scenario)):
            changes["steps"] = tuple(self.node(s) for s in node.steps)
        elif isinstance(node, A.TogetherStep):
            changes["children"] = tuple(self.node(s) for s in node.children)
        elif isinstance(node, A.Stochastic):
            changes["items"] = tuple(self.node(s) for s in node.items)
        return dataclasses.replace(node, **changes)

    def rest(self) -> tuple[str, ...]:
        return self._take_before(10**9)


# -- errors -------------------------------------------------------------------

def _describe_expected(expected: set[str], parser: Lark) -> str:
    names = []
    for term in sorted(expected):
        if term in _FRIENDLY:
            names.append(_FRIENDLY[term])
            continue
        try:
            pattern = parser.get_terminal(term).pattern
        except KeyError:
            names.append(term.lower())
            continue
        if pattern.type == "str":
            names.append(f"'{pattern.value}'")
        else:
            names.append(term.lower())
    names = sorted(set(names), key=lambda s: (not s.startswith("'"), s))
    if len(names) > 12:
        names = names[:12] + ["..."]
    if len(names) == 1:
        return names[0]
    return ", ".join(names[:-1]) + " or " + names[-1]


def _token_text(tok: Token) -> str:
    if tok.type == "_NL":
        return "the end of the line"
    if tok.type == "_INDENT":
        return "an indented line"
    if tok.type == "_DEDENT":
        return "the end of the block"
    if tok.type == "$END":
        return "the end of the file"
    return f"'{tok}'"


def _syntax_error(exc: UnexpectedInput, file: str, text: str, parser: Lark) -> ScriptError:
    lines = text.splitlines()
    if isinstance(exc, UnexpectedCharacters):
        line, col = exc.line, exc.column
        ch = text[exc.pos_in_stream] if exc.pos_in_stream < len(text) else ""
        span = Span.point(file, line, col)
        if ch == '"':
            return ScriptError("unterminated string: a file name needs a closing '\"' on the same line",
                               span)
        src = lines[line - 1] if 0 < line <= len(lines) else ""
        word = re.match(r"[A-Za-z_][A-Za-z0-9_]*", src[col - 1:])
        if word and word.group(0) != word.group(0).lower():
            w = word.group(0)
            return ScriptError(f"names are lower case: '{w}' is not a valid name",
                               Span.point(file, line, col, len(w)), f"write '{w.lower()}'")
        if ch == "\t":
            return ScriptError("tab character: use spaces", span)
        shown = repr(ch)[1:-1] if ch else "end of file"
        return ScriptError(f"unexpected character '{shown}'", span,
                           "names are [a-z_][a-z0-9_]*, numbers may carry a unit (2s, 30deg, 80%)")
    if isinstance(exc, UnexpectedToken):
        tok = exc.token
        expected = set(exc.expected) | set(getattr(exc, "accepts", None) or ())
        if tok.type in ("_DEDENT", "$END") or tok.line is None:
            # place the caret at the end of the last real line
            line = len(lines) if lines else 1
            while line > 1 and not lines[line - 1].strip():
                line -= 1
            src = lines[line - 1] if lines else ""
            span = Span.point(file, line, max(len(src.rstrip()), 0) + 1)
        elif tok.type == "_NL":
            line = tok.line
            src = lines[line - 1] if 0 < line <= len(lines) else ""
            stripped = src.split("#", 1)[0].rstrip() if '"' not in src else src.rstrip()
            span = Span.point(file, line, len(stripped) + 1)
        elif tok.type == "_INDENT":
            line = (tok.line or 1) + 1
            while line <= len(lines) and not lines[line - 1].strip():
                line += 1
            src = lines[line - 1] if 0 < line <= len(lines) else ""
            indent = len(src) - len(src.lstrip())
            span = Span(file, line, 1, line, indent + 1)
            return ScriptError("unexpected indentation", span,
                               "only the steps of a block ending in ':' are indented")
        else:
            span = Span(file, tok.line, tok.column, tok.end_line or tok.line,
                        tok.end_column or tok.column + 1)
        want = _describe_expected(expected, parser)
        hint = None
        if "_INDENT" in expected:
            want = "an indented block of steps after the line ending in ':'"
            hint = "the body of a block is indented under the line that ends in ':'"
        elif "COLON" in expected:
            hint = "a block header ends in ':'"
        elif tok.type == "NAME" and str(tok) in ("left", "right", "both", "upper"):
            hint = "limbs follow 'using', e.g. 'using left arm'"
        elif tok.type == "NUMBER" and "NUMBER" not in expected:
            hint = None
        return ScriptError(f"expected {want}, found {_token_text(tok)}", span, hint)
    if isinstance(exc, UnexpectedEOF):
        line = max(len(lines), 1)
        return ScriptError("unexpected end of file", Span.point(file, line, 1))
    return ScriptError(str(exc), Span.point(file, 1, 1))


def _check_tabs(file: str, text: str) -> list[Diagnostic]:
    out = []
    for no, line in enumerate(text.splitlines(), start=1):
        indent = line[: len(line) - len(line.lstrip(" \t"))]
        if "\t" in indent and line.strip():
            col = indent.index("\t") + 1
            out.append(Diagnostic("tab in indentation: indent with spaces",
                                  Span.point(file, no, col),
                                  "use 4 spaces per level ('mscript fmt' can't fix tabs for you)"))
    return out


def _dedent_error(exc: DedentError, file: str, text: str) -> ScriptError:
    # lark does not say where; find the first line whose indentation is not
    # one of the enclosing levels.
    stack = [0]
    for no, line in enumerate(text.splitlines(), start=1):
        if not line.strip() or line.lstrip().startswith("#"):
            continue
        ind = len(line) - len(line.lstrip(" "))
        if ind > stack[-1]:
            stack.append(ind)
            continue
        prev = stack[-1]
        while ind < stack[-1]:
            stack.pop()
        if ind != stack[-1]:
            levels = sorted(set(stack + [prev]))
            return ScriptError("this line's indentation matches no outer block",
                               Span(file, no, 1, no, ind + 1),
                               "indent it like a line above: by "
                               + " or ".join(str(x) for x in levels) + " spaces")
    return ScriptError("inconsistent indentation", Span.point(file, 1, 1))


def parse(text: str, filename: str = "<string>") -> A.Script:
    """Parse a ``.motion`` text into a :class:`Script`.

    Raises :class:`~mscript.errors.ScriptError` with a span on the first
    syntax error (all tab-indentation errors are reported together).

    >>> parse('robot g1\\nplay wave\\n').statements[0].name.name
    'g1'
    """
    if not isinstance(text, str):
        raise ScriptError(f"expected a script text, got {type(text).__name__}")
    register_source(filename, text)
    tabs = _check_tabs(filename, text)
    if tabs:
        raise ScriptError(diagnostics=tabs)
    if "\x00" in text:
        line = text[: text.index("\x00")].count("\n") + 1
        raise ScriptError("this file contains a NUL byte: is it a binary file?",
                          Span.point(filename, line, 1))
    source = text if text.endswith("\n") else text + "\n"
    parser = _parser()
    try:
        tree = parser.parse(source)
    except DedentError as exc:
        raise _dedent_error(exc, filename, text) from None
    except UnexpectedInput as exc:
        raise _syntax_error(exc, filename, text, parser) from None
    except LarkError as exc:  # pragma: no cover - any other lark complaint
        raise ScriptError(f"cannot parse: {exc}", Span.point(filename, 1, 1)) from None
    comments, blanks = _scan_layout(text)
    try:
        statements = _ToAst(filename, text.splitlines(), comments).transform(tree)
    except VisitError as exc:
        if isinstance(exc.orig_exc, ScriptError):
            raise exc.orig_exc from None
        raise
    att = _Attacher(comments, blanks)
    statements = tuple(att.node(s, top=True) for s in statements)
    end = att.rest()
    end_blank = False
    if end:
        first_end = sorted(comments)[-len(end)]
        end_blank = (first_end - 1) in blanks
    return A.Script(filename, statements, end, end_blank)
