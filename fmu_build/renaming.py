"""The modules an FMU imports, and their sources under names private to that FMU.

pythonfmu's library puts each FMU's ``resources`` folder first on
``sys.path`` and imports the entry module by name, so every package an FMU
bundles lives in the one ``sys.modules`` of the importing process: a second
FMU bundling a package of the same name (another build of the project, or a
third-party FMU with a ``fmu_kit`` of its own), or the project installed in
the host's Python, would run in its place.  :mod:`fmu_build.packaging`
therefore bundles every package under a name of its own (see
:func:`private_prefix`), and this module gives it the pieces:

- :func:`import_closure`: the bundled modules the entry module imports, by a
  static walk over the ``import`` statements of every module reached
  (function-level imports included), so that an FMU carries those and no
  build-time module;
- :func:`source_digest`: a hash of every bundled source, which goes into the
  private names, so two builds from different sources never share a name;
- :func:`rename_imports`: a module's source with every absolute import of a
  bundled package (``import X``, ``import X.Y``, ``import X.Y as Z``, ``from
  X import ...``, ``from X.Y import ...``) and every string naming one of its
  modules rewritten to the private names.  Relative imports stay as they are.

An import that cannot be followed or rewritten (a dynamic import of a
computed name, a star import from a package, an import split over lines)
raises :class:`ImportRewriteError`: the build fails rather than ship an FMU
that would import someone else's module.
"""

from __future__ import annotations

import ast
import hashlib
import io
import re
import tokenize
from pathlib import Path
from typing import Callable, Collection, Mapping

__all__ = ["ImportRewriteError", "import_closure", "source_digest", "private_prefix", "rename_imports"]

_DYNAMIC_IMPORTS = ("__import__", "import_module")


class ImportRewriteError(ValueError):
    """An import of a bundled package that cannot be followed or rewritten safely."""


def _module_file(name: str, packages: Mapping[str, Path]) -> Path | None:
    """Source file of module ``name`` of one of ``packages`` ({top-level name: folder}), or None."""
    top, *rest = name.split(".")
    path = packages[top].joinpath(*rest)
    if (path / "__init__.py").is_file():
        return path / "__init__.py"
    if rest and path.with_name(path.name + ".py").is_file():
        return path.with_name(path.name + ".py")
    return None


def _where(filename: str, node: ast.AST) -> str:
    return f"{filename}:{getattr(node, 'lineno', '?')}"


def _imported_names(tree: ast.AST, module: str, is_package: bool, packages: Mapping[str, Path],
                    computed_imports_allowed: bool) -> list[tuple[str, bool]]:
    """(absolute name, must be a module) for each import in ``tree`` of a bundled package.

    ``from X import name`` gives ``(X, True)`` and ``(X.name, False)``: ``name``
    is a submodule or a name that ``X`` defines.
    """
    names: list[tuple[str, bool]] = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names += [(alias.name, True) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                parts = module.split(".") if is_package else module.split(".")[:-1]
                if node.level > len(parts):
                    raise ImportRewriteError(f"{_where(module, node)}: relative import beyond the top-level "
                                             f"package of {module}")
                base = ".".join(parts[:len(parts) - node.level + 1] + ([node.module] if node.module else []))
            else:
                base = node.module or ""
            if base.split(".")[0] not in packages:
                continue
            names.append((base, True))
            for alias in node.names:
                if alias.name != "*":
                    names.append((f"{base}.{alias.name}", False))
                elif getattr(_module_file(base, packages), "name", "") == "__init__.py":
                    raise ImportRewriteError(f"{_where(module, node)}: star import from the package {base} "
                                             "(its submodules cannot be followed)")
        elif isinstance(node, ast.Call):
            func = node.func
            called = func.id if isinstance(func, ast.Name) else func.attr if isinstance(func, ast.Attribute) else ""
            if called in _DYNAMIC_IMPORTS:
                first = node.args[0] if node.args else None
                literal = isinstance(first, ast.Constant) and isinstance(first.value, str)
                if not literal and computed_imports_allowed:
                    continue
                if not literal or first.value.startswith("."):
                    raise ImportRewriteError(f"{_where(module, node)}: {called}() of a computed or relative "
                                             "name cannot be followed into the bundled packages")
                names.append((first.value, True))
    return [(name, required) for name, required in names if name.split(".")[0] in packages]


def import_closure(entry_source: str, packages: Mapping[str, Path], entry_name: str = "<entry>",
                   computed_imports_in: Collection[str] = (),
                   source_of: Callable[[str, Path], str] | None = None) -> dict[str, Path]:
    """The modules of ``packages`` that the entry module imports, directly or not: {module name: source}.

    ``packages`` maps each bundled top-level package name to its folder.  Every
    module reached is parsed and all its ``import`` statements followed, those
    inside functions and ``if`` blocks too (whether they run or not), and with
    each module its parent packages' ``__init__``.  ``from X import name``
    counts ``X.name`` when that is a module.  Imports of other packages (the
    standard library, numpy, ...) are left to the importing Python.

    A dynamic import (``__import__``, ``importlib.import_module``) of a
    literal name is followed; one of a computed name cannot be, and raises,
    except in the top-level packages ``computed_imports_in``, vouched for by
    the caller not to import bundled modules that way.

    ``source_of(module, path)`` gives the text of a module from its file
    (default: the file's text), for a bundle that carries a module changed.

    Raises:
        ImportRewriteError: A bundled module that does not exist, or an import
            that cannot be followed (see the module docstring).
    """
    found: dict[str, Path] = {}
    pending = [(entry_name, entry_source, False)]
    while pending:
        module, source, is_package = pending.pop()
        tree = ast.parse(source, filename=module)
        computed_allowed = module.split(".")[0] in computed_imports_in
        for name, required in _imported_names(tree, module, is_package, packages, computed_allowed):
            parts = name.split(".")
            for k in range(1, len(parts) + 1):
                candidate = ".".join(parts[:k])
                if candidate in found:
                    continue
                path = _module_file(candidate, packages)
                if path is None:
                    if required or k < len(parts):
                        raise ImportRewriteError(f"{module} imports {name}, but the bundled package "
                                                 f"{parts[0]} has no module {candidate}")
                    break  # `from X import name`: a name that X defines, not a module
                found[candidate] = path
                source = source_of(candidate, path) if source_of else path.read_text(encoding="utf-8")
                pending.append((candidate, source, path.name == "__init__.py"))
    return dict(sorted(found.items()))


def source_digest(entry_source: str, modules: Mapping[str, Path]) -> str:
    """Hex SHA-256 of the entry module's source and every module's name and source bytes."""
    digest = hashlib.sha256(b"entry\0" + entry_source.encode("utf-8"))
    for name in sorted(modules):
        digest.update(b"\0module\0" + name.encode() + b"\0" + modules[name].read_bytes())
    return digest.hexdigest()


def private_prefix(model_identifier: str, digest: str) -> str:
    """``_<model identifier, lower case>_<first 12 hex digits of digest>_``: prefixed to each bundled package."""
    return f"_{model_identifier.lower()}_{digest[:12]}_"


def rename_imports(source: str, renames: Mapping[str, str], filename: str = "<source>") -> str:
    """``source`` with its absolute imports of the packages in ``renames`` ({plain: private}) rewritten.

    ``import X`` becomes ``import P as X`` and ``import X.Y`` becomes ``import
    P.Y, P as X``, so the module sees the names it bound before; ``import X.Y
    as Z`` becomes ``import P.Y as Z``; ``from X.Y import ...`` becomes ``from
    P.Y import ...``.  A string literal that is exactly a module name of a
    renamed package (``"X"``, ``"X.Y"``) is renamed too.  Line numbers are
    kept.  The result is parsed again and checked to import no plain name.

    Raises:
        ImportRewriteError: An import spread over several lines, or one the
            rewrite missed.
    """
    tree = ast.parse(source, filename=filename)
    lines = source.splitlines(keepends=True)
    starts = [0]
    for line in lines:
        starts.append(starts[-1] + len(line))

    def offset(lineno: int, byte_col: int) -> int:  # ast columns count UTF-8 bytes
        return starts[lineno - 1] + len(lines[lineno - 1].encode("utf-8")[:byte_col].decode("utf-8"))

    def renamed(name: str) -> str:
        top, dot, rest = name.partition(".")
        return renames[top] + dot + rest

    def single_line(node: ast.AST, what: str) -> None:
        if node.lineno != node.end_lineno:
            raise ImportRewriteError(f"{_where(filename, node)}: {what} spread over several lines cannot be "
                                     "rewritten; write it on one line")

    edits: list[tuple[int, int, str]] = []
    tokens = list(tokenize.generate_tokens(io.StringIO(source).readline))
    token_at = {tok.start: k for k, tok in enumerate(tokens)}
    in_fstring = {id(part) for node in ast.walk(tree) if isinstance(node, ast.JoinedStr)
                  for part in ast.walk(node)}
    module_name = re.compile(r"^(%s)(\.[A-Za-z_]\w*)*$" % "|".join(map(re.escape, renames)))
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                top = alias.name.split(".")[0]
                if top not in renames:
                    continue
                single_line(alias, "an import")
                if alias.asname:
                    text = f"{renamed(alias.name)} as {alias.asname}"
                elif "." in alias.name:
                    text = f"{renamed(alias.name)}, {renames[top]} as {top}"
                else:
                    text = f"{renames[top]} as {top}"
                edits.append((offset(alias.lineno, alias.col_offset),
                              offset(alias.end_lineno, alias.end_col_offset), text))
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module.split(".")[0] in renames:
            column = offset(node.lineno, node.col_offset) - starts[node.lineno - 1]
            first, last = _from_module_tokens(tokens, token_at.get((node.lineno, column)), node, filename)
            if first.start[0] != last.end[0]:
                raise ImportRewriteError(f"{_where(filename, node)}: a module name spread over several lines "
                                         "cannot be rewritten; write it on one line")
            edits.append((starts[first.start[0] - 1] + first.start[1], starts[last.end[0] - 1] + last.end[1],
                          renamed(node.module)))
        elif (isinstance(node, ast.Constant) and isinstance(node.value, str) and id(node) not in in_fstring
              and module_name.match(node.value)):
            single_line(node, "a string naming a module")
            edits.append((offset(node.lineno, node.col_offset), offset(node.end_lineno, node.end_col_offset),
                          repr(renamed(node.value))))
    text = source
    for start, end, replacement in sorted(edits, reverse=True):
        text = text[:start] + replacement + text[end:]
    _check_renamed(text, renames, filename)
    return text


def _from_module_tokens(tokens: list[tokenize.TokenInfo], k: int | None, node: ast.ImportFrom,
                        filename: str) -> tuple[tokenize.TokenInfo, tokenize.TokenInfo]:
    """The first and last token of the module name of ``from <module> import``; ``k``: the ``from`` token."""
    if k is None or tokens[k].string != "from":
        raise ImportRewriteError(f"{_where(filename, node)}: no 'from' token where the import starts")
    name_tokens = []
    for token in tokens[k + 1:]:
        if token.type == tokenize.NAME and token.string == "import":
            break
        if token.type not in (tokenize.NL, tokenize.COMMENT):
            name_tokens.append(token)
    return name_tokens[0], name_tokens[-1]


def _check_renamed(text: str, renames: Mapping[str, str], filename: str) -> None:
    """Raise if ``text`` still imports a plain name of ``renames`` (absolute imports)."""
    for node in ast.walk(ast.parse(text, filename=filename)):
        plain = []
        if isinstance(node, ast.Import):
            plain = [a.name for a in node.names if a.name.split(".")[0] in renames]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module.split(".")[0] in renames:
            plain = [node.module]
        if plain:
            raise ImportRewriteError(f"{_where(filename, node)}: still imports {plain[0]} after renaming")
