"""Sphinx directives that generate colswarm's references from the code.

``colswarm-cli``
    The command line, from ``colswarm.cli.build_parser()``: one section per
    subcommand with its description, its usage line (as argparse writes it)
    and each option with its help text.  Nothing is written by hand, so the
    page cannot drift from the parser.

``colswarm-commands``
    The list of subcommands with the one-line help of each (as
    ``colswarm --help`` lists them).

``colswarm-schema``
    The scenario schema, from ``colswarm.config.schema_markdown()`` (what
    ``colswarm schema`` prints), parsed as Markdown at build time.

And a check: every name of ``colswarm.__all__`` (but the data ``PATTERNS``'s
dict, whose entry is checked all the same) must be documented on an API page,
in the module it comes from; a name added to ``__all__`` without a page
entry is a warning, which ``sphinx-build -W`` makes an error.
"""

from __future__ import annotations

import argparse
from typing import Any

from docutils import nodes
from docutils.statemachine import StringList
from sphinx.application import Sphinx
from sphinx.environment import BuildEnvironment
from sphinx.util import logging
from sphinx.util.docutils import SphinxDirective

logger = logging.getLogger(__name__)

#: the width argparse wraps usage lines at (independent of the terminal of the build)
USAGE_WIDTH = 88


def _subcommands(parser: argparse.ArgumentParser) -> list[tuple[str, argparse.ArgumentParser]]:
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            return list(action.choices.items())
    return []


def _usage(parser: argparse.ArgumentParser) -> str:
    formatter = argparse.HelpFormatter(prog=parser.prog, width=USAGE_WIDTH)
    formatter.add_usage(parser.usage, parser._actions, parser._mutually_exclusive_groups,
                        prefix="")
    return formatter.format_help().strip()


def _invocation(action: argparse.Action) -> str:
    """``-o, --out DIR`` for an option, ``SCENARIO`` for a positional."""
    formatter = argparse.HelpFormatter(prog="colswarm", width=USAGE_WIDTH)
    return formatter._format_action_invocation(action)


def _help(parser: argparse.ArgumentParser, action: argparse.Action) -> str:
    if not action.help:
        return ""
    formatter = argparse.HelpFormatter(prog=parser.prog, width=USAGE_WIDTH)
    return formatter._expand_help(action)


def _option_list(parser: argparse.ArgumentParser) -> nodes.definition_list:
    dl = nodes.definition_list()
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            continue
        item = nodes.definition_list_item()
        term = nodes.term()
        term += nodes.literal(text=_invocation(action))
        item += term
        definition = nodes.definition()
        text = _help(parser, action)
        if action.choices is not None and not isinstance(action, argparse._SubParsersAction):
            choices = ", ".join(str(c) for c in action.choices)
            text = f"{text} (one of: {choices})" if text else f"one of: {choices}"
        if action.required and action.option_strings:
            text = f"{text} Required." if text else "Required."
        definition += nodes.paragraph(text=text or "")
        item += definition
        dl += item
    return dl


class CliDirective(SphinxDirective):
    """Render ``colswarm.cli.build_parser()``: the program, then each subcommand."""

    has_content = False

    def _section(self, title: str, key: str) -> nodes.section:
        section = nodes.section()
        section["ids"].append(nodes.make_id(f"cli-{key}"))
        section["names"].append(nodes.fully_normalize_name(title))
        section += nodes.title(text=title)
        self.state.document.note_implicit_target(section, section)
        return section

    def run(self) -> list[nodes.Node]:
        from colswarm.cli import build_parser

        parser = build_parser()
        out: list[nodes.Node] = []
        if parser.description:
            out.append(nodes.paragraph(text=parser.description))
        out.append(nodes.literal_block(text=_usage(parser), language="text"))
        out.append(_option_list(parser))
        if parser.epilog:
            out.append(nodes.paragraph(text=parser.epilog))
        for name, sub in _subcommands(parser):
            section = self._section(f"colswarm {name}", name)
            if sub.description:
                section += nodes.paragraph(text=sub.description)
            section += nodes.literal_block(text=_usage(sub), language="text")
            section += _option_list(sub)
            out.append(section)
        return out


class CommandsDirective(SphinxDirective):
    """The subcommands of ``colswarm.cli.build_parser()``, each with its one-line help."""

    has_content = False

    def run(self) -> list[nodes.Node]:
        from colswarm.cli import build_parser

        parser = build_parser()
        helps: dict[str, str] = {}
        for action in parser._actions:
            if isinstance(action, argparse._SubParsersAction):
                helps = {a.dest: a.help or "" for a in action._choices_actions}
        dl = nodes.definition_list()
        for name, _sub in _subcommands(parser):
            item = nodes.definition_list_item()
            term = nodes.term()
            term += nodes.literal(text=f"colswarm {name}")
            item += term
            definition = nodes.definition()
            definition += nodes.paragraph(text=helps.get(name, ""))
            item += definition
            dl += item
        return [dl]


class SchemaDirective(SphinxDirective):
    """Parse a module's ``schema_markdown()`` (Markdown) in place: the module
    named by the optional argument (``colswarm.experiments.sweep``,
    ``colswarm.experiments.tune``), by default ``colswarm.config``."""

    has_content = False
    optional_arguments = 1

    def run(self) -> list[nodes.Node]:
        import importlib

        name = self.arguments[0] if self.arguments else "colswarm.config"
        schema_markdown = importlib.import_module(name).schema_markdown
        container = nodes.container(classes=["colswarm-schema"])
        lines = StringList(schema_markdown().splitlines(), source=f"{name}.schema_markdown")
        self.state.nested_parse(lines, self.content_offset, container)
        return [container]


def check_public_api(app: Sphinx, env: BuildEnvironment) -> None:
    """Warn for each name of ``colswarm.__all__`` that no API page documents."""
    import colswarm

    documented = set(env.get_domain("py").objects)  # type: ignore[attr-defined]
    for name in colswarm.__all__:
        obj = getattr(colswarm, name)
        module = getattr(obj, "__module__", None)
        if not isinstance(module, str) or not module.startswith("colswarm"):
            module = f"colswarm.{colswarm._HOME[name]}"  # data such as PATTERNS
        if f"{module}.{name}" not in documented:
            logger.warning("colswarm.%s (%s.%s) is not documented on any API page "
                           "(docs/api/*.md)", name, module, name)


def setup(app: Sphinx) -> dict[str, Any]:
    app.connect("env-check-consistency", check_public_api)
    app.add_directive("colswarm-cli", CliDirective)
    app.add_directive("colswarm-commands", CommandsDirective)
    app.add_directive("colswarm-schema", SchemaDirective)
    return {"version": "1", "parallel_read_safe": True, "parallel_write_safe": True}
