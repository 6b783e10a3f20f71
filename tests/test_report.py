"""The report build: HTML/PDF/JSON content, determinism, atomic writes, escaping, PDF backend.

Two full builds with the same inputs (the determinism check): the suite's shared build
(``light_report``, conftest.py) and one made here; the other tests read the shared build or reuse
its computed results through a patched ``collect`` so the suite stays fast.
"""

from __future__ import annotations

import builtins
import copy
import json
import re
from pathlib import Path

import pytest
from report_pages import EPOCH, LIGHT_CONFIG, ReportPage, fake_git, parse_page

import quadanalysis.provenance as provenance_module
from quadanalysis import publish, report, report_pdf
from quadanalysis.config import load_config, parse_config
from quadanalysis.report import (
    FIGURE_MANIFEST,
    PDFBackendError,
    build_report,
    format_number,
)

PAPER_CAPTIONS = [
    "Fig. 3. Open loop system response",
    "Fig. 4. System response with PID",
    "Fig. 5. System response with MPC",
    "Fig. 6. System response with SMC",
    "Fig. 7. Reference Trajectory by PID",
    "Fig. 8. Reference Trajectory by MPC",
    "Fig. 9. Reference Trajectory by SMC",
]
TABLE1 = [
    ("PID", "K_p", "8.85"),
    ("PID", "K_i", "1.65"),
    ("PID", "K_d", "5.06"),
    ("MPC", "N_ch", "3"),
    ("MPC", "N_ph", "80"),
    ("MPC", "R", "0.3"),
    ("SMC", "K_a", "18"),
    ("SMC", "K_b", "14"),
    ("SMC", "c", "4"),
]


def _strict_json(text: str):
    def reject(token):
        raise ValueError(f"non-strict JSON token {token}")

    return json.loads(text, parse_constant=reject)


@pytest.fixture(scope="module")
def builds(light_report, tmp_path_factory):
    """Two complete builds (same inputs) and the computed results of the first: the first is
    the suite's shared build (``light_report``, conftest.py), the second is made here, in the
    same process after it."""
    base = tmp_path_factory.mktemp("reports")
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("SOURCE_DATE_EPOCH", EPOCH)
        mp.setattr(provenance_module, "_git", fake_git)
        second = build_report(load_config(light_report.config), base / "b")
    return {"a": light_report.out, "b": base / "b",
            "collected": copy.deepcopy(light_report.collected), "steps": light_report.steps,
            "first": light_report.summary, "second": second}  # fmt: skip


@pytest.fixture()
def cached_collect(builds, monkeypatch):
    """Make build_report reuse the computed results (fast rebuilds)."""
    monkeypatch.setenv("SOURCE_DATE_EPOCH", EPOCH)

    def fake(config, progress=None, **options):
        return report.Collected.done(*copy.deepcopy(builds["collected"]))

    monkeypatch.setattr(report, "collect_pending", fake)
    return builds["collected"]


@pytest.fixture(scope="module")
def html(builds):
    return (builds["a"] / "report.html").read_text(encoding="utf-8")


@pytest.fixture(scope="module")
def page(html):
    return parse_page(html)


@pytest.fixture(scope="module")
def results(builds):
    return _strict_json((builds["a"] / "results.json").read_text(encoding="utf-8"))


@pytest.fixture(scope="module")
def pdf_text(builds):
    from pypdf import PdfReader

    reader = PdfReader(str(builds["a"] / "report.pdf"))
    pages = [" ".join((p.extract_text() or "").split()) for p in reader.pages]
    return pages


# --------------------------------------------------------------------------------------------
# files and structure
# --------------------------------------------------------------------------------------------


def test_files_produced(builds):
    out = builds["a"]
    for name in ("report.html", "report.pdf", "results.json"):
        assert (out / name).stat().st_size > 1000
    for number in range(3, 10):
        for kind in ("svg", "png", "csv"):
            assert (out / "figures" / f"fig{number}.{kind}").is_file()
    for number in range(4, 10):
        for kind in ("svg", "png", "csv"):
            assert (out / "figures" / f"fig{number}_limited.{kind}").is_file()
    assert (out / "metrics.csv").stat().st_size > 1000
    for scenario in ("step", "trapezoid", "sine"):
        assert (out / "figures" / f"overlay-{scenario}.png").is_file()
    # nothing left behind by the staging directory
    assert not [p for p in out.parent.iterdir() if p.name.startswith(".a.build-")]
    assert builds["first"]["failed_sections"] == [], builds["collected"][0]["sections"]
    assert builds["steps"] and all(isinstance(s, str) for s in builds["steps"])


def test_html_parses_and_is_balanced(page, html):
    assert html.startswith("<!DOCTYPE html>")
    assert page.mismatched == 0
    assert page.stack == []


def test_no_template_syntax_left(html):
    for token in ("{{", "}}", "{%", "%}", "{#"):
        assert token not in html


def test_self_contained(builds, page, html):
    assert "<script" not in html.lower()
    images = [a for tag, a in page.attrs if tag == "img"]
    assert len(images) >= 10
    for attrs in images:
        assert attrs["src"].startswith("data:image/png;base64,")
    relative = []
    for tag, attrs in page.attrs:
        for key in ("src", "href"):
            value = attrs.get(key)
            if value is not None and not value.startswith(("data:", "#")):
                # a relative link to a file of this build, never a URL or an absolute path
                assert "://" not in value and not value.startswith("/"), (tag, value)
                assert (builds["a"] / value).is_file(), value
                relative.append(value)
    assert {"results.json", "metrics.csv", "figures/fig3.csv", "figures/fig9.csv"} <= set(relative)
    anchors = {a["id"] for _tag, a in page.attrs if "id" in a}
    for _tag, attrs in page.attrs:
        if attrs.get("href", "").startswith("#"):
            assert attrs["href"][1:] in anchors, attrs["href"]
    assert "<style>" in html and "<link" not in html
    assert not re.search(r"url\((?!data:)", html)


def test_table_of_contents(page, html, pdf_text):
    nav = re.search(r"<nav\b[^>]*>(.*?)</nav>", html, re.S)
    assert nav, "no nav element"
    targets = re.findall(r'href="#([\w-]+)"', nav.group(1))
    sections = re.findall(r'<section id="([\w-]+)"', html)
    assert targets[: len(sections)] == sections
    # the PDF's contents give each section's page, and the page holds that section
    first = pdf_text[0]
    assert re.search(r"Scorecard: the verdicts at a glance\W*\d+", first)
    claims_page = int(re.search(r"The paper's claims, one by one\W*(\d+)", first).group(1))
    assert "9. The paper's claims, one by one" in pdf_text[claims_page - 1]


def test_scorecard_comes_first(page, html, results):
    assert html.index('id="scorecard"') < html.index("Fig. 3")
    assert html.index('id="scorecard"') < html.index('<section id="figures"')
    rows = page.tables["scorecard-claims"][1:]
    assert len(rows) == len(results["claims"])
    for row, claim in zip(rows, results["claims"], strict=True):
        assert row[1] == claim["verdict"]
    counts = results["summary"]["verdict_counts"]
    assert sum(counts.values()) == len(results["claims"])
    shown = " ".join(" ".join(r) for r in [page.text])
    for verdict, count in counts.items():
        assert f"{verdict} {count}" in " ".join(shown.split())
    assert '<figure id="figure-scorecard">' in html
    assert "scorecard-numbers" in page.tables


def test_every_anchor_is_unique(html):
    # a figure's id is figure-<key>: a figure key may be a section's or a table's id too
    ids = re.findall(r'\sid="([^"]+)"', html)
    assert len(ids) > 50
    assert sorted({i for i in ids if ids.count(i) > 1}) == []


def test_scorecard_is_one_page_of_the_pdf(pdf_text, results):
    first = next(i for i, text in enumerate(pdf_text) if "1. Scorecard" in text)
    page = pdf_text[first]
    assert "Key numbers" in page and "Fig. S1." in page
    last = "Sensitivity (section 10)" if results.get("sensitivity") else "Key numbers"
    assert last in page
    assert pdf_text[first + 1].startswith("2. Model and corrections")


def test_paper_figures_in_order_with_captions(page):
    paper = [c for c in page.captions if re.match(r"Fig\. [3-9]\.", c)]
    assert [c[: len(expected)] for c, expected in zip(paper, PAPER_CAPTIONS, strict=True)] == (
        PAPER_CAPTIONS
    )
    assert len(paper) == 7


def test_manifest_fixed():
    assert [s.label for s in FIGURE_MANIFEST] == [f"Fig. {n}" for n in range(3, 10)]
    assert [f"{s.label}. {s.caption}" for s in FIGURE_MANIFEST] == PAPER_CAPTIONS


def test_table1_side_by_side(page):
    rows = page.tables["table1-values"]
    body = [r for r in rows if r and r[0] in ("PID", "MPC", "SMC")]
    assert len(body) == 9
    for (controller, name, value), row in zip(TABLE1, body, strict=True):
        assert row[0] == controller
        assert row[1].startswith(name + " ")
        assert row[2] == value  # paper
        assert row[3] == value  # used in this run (read back from settings())
        assert row[4] == "yes"


def test_claims_use_the_four_level_scale(results):
    verdicts = {"reproduced", "partly", "contradicted", "not testable"}
    assert {c["verdict"] for c in results["claims"]} <= verdicts
    assert len(results["claims"]) >= 10
    (better,) = [c for c in results["claims"] if "much better performance" in c["quote"]]
    # its errors are 10 and 21 times the PID's: the evidence runs against the claim
    assert better["verdict"] == "contradicted"
    failed = [p for p in better["parts"] if p["result"] == "fails"]
    assert failed and "much better" in failed[0]["says"]


def test_claims_are_readable(html, results):
    """The reader's view of the claims: no slugs, no result paths (they sit in details)."""
    section = re.search(r'<section id="claims">(.*?)</section>', html, re.S).group(1)
    visible = re.sub(r"<details>.*?</details>", " ", section, flags=re.S)
    visible = re.sub(r'(id|href)="[^"]*"', " ", visible)
    text = " ".join(re.sub(r"<[^>]+>", " ", visible).split())
    for claim in results["claims"]:
        assert claim["id"] not in text, claim["id"]
    # a results.json path (stability.mpc.dt) or a key (overshoot_pct) is not for the reader
    assert not re.search(r"\b(scenarios|stability|robustness|metrics|table1)\.\w", text)
    symbols = ("U1_max", "h_d", "z_d", "K_mpc", "k_low", "K_y", "r_w", "ż_d")
    for word in re.findall(r"\b\w+_\w+\b", text):
        assert word in symbols, word
    assert section.count("<details>") == len(results["claims"])
    import html as html_module

    expression = results["claims"][0]["criteria"][0]["expression"]
    assert html_module.escape(expression, quote=False) in section  # in the details


def test_physical_limits_recorded(results):
    smc = results["scenarios"]["step"]["smc"]["physical_limits"]
    assert smc["min_u1"] < 0 and smc["time_below_zero"] > 0 and not smc["within_limits"]
    for scenario, group in results["limited"]["scenarios"].items():
        for name, entry in group.items():
            assert entry["physical_limits"]["within_limits"], (scenario, name)
    assert set(results["limited"]["scenarios"]["step"]) >= {"pid", "mpc", "smc", "smc-tanh"}


def test_appendix_figures_numbered_in_order_of_appearance(page):
    labels = [c.split(".")[1].strip() for c in page.captions if c.startswith("Fig. ")]
    for series in ("S", "A", "R", "L"):
        numbers = [int(x[1:]) for x in labels if re.fullmatch(rf"{series}\d+", x)]
        assert numbers == sorted(numbers), (series, numbers)
        if series != "L":
            assert numbers == list(range(1, len(numbers) + 1)), (series, numbers)


def test_parameters_marked_with_origin(page):
    table = next(t for t in page.tables.values() if t and t[0][:2] == ["symbol", "quantity"])
    body = table[1:]
    assert {r[0] for r in body} >= {"m", "g", "l", "Ixx", "b", "d", "U1_max"}
    for row in body:
        assert row[4].startswith(("from the paper", "our assumption"))
        # the origin is said once: "our assumption: OS4 ...", never twice
        assert row[4].count("our assumption") == 1, row[4]


def test_errata_listed(html):
    for text in ("Eq (1) is not a valid rotation matrix", "Eq (17), ż row", "ηᵀA1η",
                 "V̇ ≤ −η|s|"):  # fmt: skip
        assert text in html


# --------------------------------------------------------------------------------------------
# results.json
# --------------------------------------------------------------------------------------------


def test_results_json_strict_and_sorted(builds, results):
    text = (builds["a"] / "results.json").read_text(encoding="utf-8")
    assert "NaN" not in text and "Infinity" not in text
    assert text == json.dumps(results, indent=2, sort_keys=True, allow_nan=False) + "\n"
    assert set(results) >= {"provenance", "parameters", "table1", "table1_comparison",
                            "open_loop", "scenarios", "stability", "claims", "figures",
                            "sections", "summary"}  # fmt: skip
    assert results["provenance"]["source_date_epoch"] == int(EPOCH)
    for pkg in ("control", "numpy", "scipy", "osqp", "matplotlib", "jinja2", "weasyprint"):
        assert results["provenance"]["packages"][pkg]


def _row(page: ReportPage, table_id: str, first_cell_prefix: str) -> list[str]:
    return next(r for r in page.tables[table_id] if r and r[0].startswith(first_cell_prefix))


def test_json_agrees_with_html(page, results, html):
    step = results["scenarios"]["step"]
    columns = list(report.METRIC_COLUMNS["step"])
    for controller in ("pid", "mpc", "smc"):
        row = _row(page, "metrics-step", controller.upper())
        for index, key in enumerate(columns, start=1):
            assert row[index] == format_number(step[controller]["metrics"][key]), (controller, key)
    trap = results["scenarios"]["trapezoid"]["mpc"]["metrics"]
    row = _row(page, "metrics-trapezoid", "MPC")
    assert row[list(report.METRIC_COLUMNS["tracking"]).index("lag") + 1] == format_number(
        trap["lag"]
    )
    mass = next(r for r in results["parameters"]["rows"] if r["name"] == "m")["value"]
    assert f">{format_number(mass)}<" in html
    free_fall = results["open_loop"]["free_fall"]
    assert format_number(free_fall["final_altitude"]) in html
    assert results["provenance"]["config_hash"] in html
    assert results["provenance"]["git_revision"] in html


# --------------------------------------------------------------------------------------------
# PDF
# --------------------------------------------------------------------------------------------


def test_pdf_text(pdf_text):
    assert len(pdf_text) >= 5
    total = len(pdf_text)
    for number, text in enumerate(pdf_text, start=1):
        assert f"Page {number} of {total}" in text
    everything = " ".join(pdf_text)
    for caption in PAPER_CAPTIONS:
        assert caption in everything
    assert "Table 1. Controller parameters" in everything
    table_page = next(t for t in pdf_text if "Table 1. Controller parameters" in t)
    for _controller, name, value in TABLE1:
        assert re.search(rf"{re.escape(name)} \(\w+\) {re.escape(value)} {re.escape(value)} yes",
                         table_page), (name, value)  # fmt: skip


def test_pdf_pages_render_without_overflow(builds):
    import numpy as np
    import pypdfium2 as pdfium
    import pypdfium2.raw as raw

    mm = 72.0 / 25.4
    document = pdfium.PdfDocument(str(builds["a"] / "report.pdf"))
    try:
        for index in range(len(document)):
            pdf_page = document[index]
            width, height = pdf_page.get_size()
            assert (round(width / mm), round(height / mm)) == (210, 297)  # A4
            for obj in pdf_page.get_objects(filter=[raw.FPDF_PAGEOBJ_IMAGE]):
                left, bottom, right, top = obj.get_bounds()
                assert left >= 14 * mm and right <= width - 14 * mm, (index, obj.get_bounds())
                assert bottom >= 16 * mm and top <= height - 16 * mm, (index, obj.get_bounds())
            image = np.asarray(pdf_page.render(scale=1.0).to_pil().convert("L"))
            assert (image < 200).mean() > 0.002, f"page {index + 1} is blank"
            edge = round(5 * mm)  # nothing may touch the outer 5 mm of the sheet
            for strip in (image[:, :edge], image[:, -edge:], image[:edge, :], image[-edge:, :]):
                assert (strip < 245).sum() == 0, f"page {index + 1}: content in the margin"
    finally:
        document.close()


# --------------------------------------------------------------------------------------------
# determinism, atomicity, escaping, PDF backend, validation
# --------------------------------------------------------------------------------------------


def test_two_builds_byte_identical(builds):
    a, b = builds["a"], builds["b"]
    names = sorted(p.relative_to(a).as_posix() for p in a.rglob("*") if p.is_file())
    assert names == sorted(p.relative_to(b).as_posix() for p in b.rglob("*") if p.is_file())
    assert any(n.endswith(".svg") for n in names)
    for name in names:
        assert (a / name).read_bytes() == (b / name).read_bytes(), name


def _snapshot(directory: Path) -> dict[str, bytes]:
    return {
        p.relative_to(directory).as_posix(): p.read_bytes()
        for p in directory.rglob("*")
        if p.is_file()
    }


@pytest.mark.parametrize("where", ["render_pdf", "write"])
def test_failed_build_leaves_previous_report(tmp_path, cached_collect, monkeypatch, where):
    out = tmp_path / "out"
    build_report(load_config(None), out, formats=("html",))
    (out / "report.pdf").write_bytes(b"previous pdf")
    before = _snapshot(out)

    if where == "render_pdf":

        def boom(html):
            raise RuntimeError("interrupted")

        monkeypatch.setattr(report, "render_pdf", boom)
    else:
        calls = {"n": 0}
        original = publish._write_file

        def boom(path, data):
            calls["n"] += 1
            if calls["n"] == 5:
                raise KeyboardInterrupt
            original(path, data)

        monkeypatch.setattr(publish, "_write_file", boom)
    with pytest.raises((RuntimeError, KeyboardInterrupt)):
        build_report(load_config(None), out)
    assert _snapshot(out) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]  # staging removed


class _StillRendering(report.Collected):
    """A collection whose figures are still rendering: ``draft`` as it was drawn, then
    ``finished`` (which may differ: a figure that failed to render)."""

    def __init__(self, drafted, finished):
        super().__init__()
        self.drafted, self.finished, self.asked = drafted, finished, []

    def draft(self):
        results, images = self.drafted
        sizes = {key: report_pdf.png_size_of(files["png"]) for key, files in images.items()}
        return copy.deepcopy(results), sizes

    def png(self, key):
        self.asked.append(key)
        return self.finished[1][key]["png"]

    def finish(self):
        return copy.deepcopy(self.finished)


def _fake_layout(monkeypatch):
    """lay_out_pdf recording the HTML it lays out and the PNGs the write takes."""
    seen = {}

    class Layout:
        def write(self, pngs):
            seen["written"] = {k: pngs(k) for k in re.findall(r"pending-([\w.-]+)", seen["html"])}
            return b"%PDF laid out"

    def lay_out(html, sizes):
        seen["html"], seen["sizes"] = html, sizes
        return Layout()

    monkeypatch.setattr(report, "lay_out_pdf", lay_out)
    monkeypatch.setattr(report, "render_pdf", lambda html: b"%PDF plain " + html[-40:].encode())
    return seen


def test_the_pdf_is_laid_out_while_figures_render_and_the_html_is_the_plain_one(
    cached_collect, monkeypatch
):
    seen = _fake_layout(monkeypatch)
    results, images = copy.deepcopy(cached_collect)
    collected = _StillRendering((results, images), (results, images))
    out = report._render(collected, ("html", "pdf"), None)
    assert out[2] == report.render_html(results, images)  # the HTML, figures filled in
    assert out[3] == b"%PDF laid out" and out[4] is None
    assert set(seen["written"]) == {k for k, e in results["figures"].items() if e["status"] == "ok"}
    assert all(seen["written"][k] == images[k]["png"] for k in seen["written"])
    assert "base64" not in seen["html"]  # laid out with placeholders, not the images


def test_a_figure_failing_after_the_layout_renders_html_and_pdf_again(cached_collect, monkeypatch):
    seen = _fake_layout(monkeypatch)
    results, images = copy.deepcopy(cached_collect)
    failed = copy.deepcopy(results)
    failed["figures"]["fig7"].update(status="failed", error="RuntimeError: boom", files={})
    failed["summary"]["failed_figures"] = ["fig7"]
    rest = {k: v for k, v in images.items() if k != "fig7"}
    collected = _StillRendering((results, images), (failed, rest))
    out = report._render(collected, ("html", "pdf"), None)
    html = report.render_html(failed, rest)
    assert out[0] == failed and out[2] == html and "RuntimeError: boom" in html
    assert out[3] == b"%PDF plain " + html[-40:].encode()  # not the stale layout
    assert "html" in seen


def test_a_png_of_another_size_than_declared_renders_the_pdf_the_plain_way(
    cached_collect, monkeypatch
):
    """The PDF is laid out from the figures' declared sizes before their PNGs exist: one
    declared a pixel off its PNG (a drawing function's size out of step with its declaration)
    is refused when the PNG is written in, and the PDF is rendered the plain way."""
    pytest.importorskip("weasyprint")
    monkeypatch.setattr(report, "render_pdf", lambda html: b"%PDF plain " + html[-40:].encode())
    results, images = copy.deepcopy(cached_collect)

    class DeclaredOff(_StillRendering):
        def draft(self):
            drafted, sizes = super().draft()
            width, height = sizes["fig4"]
            sizes["fig4"] = (width, height + 1)
            return drafted, sizes

    steps: list[str] = []
    out = report._render(DeclaredOff((results, images), (results, images)), ("html", "pdf"),
                         steps.append)  # fmt: skip
    html = report.render_html(results, images)
    assert out[2] == html and out[3] == b"%PDF plain " + html[-40:].encode() and out[4] is None
    assert steps == ["render HTML", "lay out PDF", "write PDF", "render HTML", "render PDF"]


def test_markup_in_config_is_escaped(tmp_path, cached_collect, monkeypatch):
    config = parse_config("# <script>alert('x')</script>\n", path="<script>evil</script>.toml")
    collected = copy.deepcopy(cached_collect)
    collected[0]["provenance"] = provenance_module.provenance(config)
    collected[0]["scenarios"]["step"]["pid"]["error"] = "<img src=x onerror=alert(1)>"
    monkeypatch.setattr(
        report,
        "collect_pending",
        lambda c, p=None, **o: report.Collected.done(*copy.deepcopy(collected)),
    )
    build_report(config, tmp_path / "out", formats=("html",))
    html = (tmp_path / "out" / "report.html").read_text(encoding="utf-8")
    assert "<script" not in html
    assert "&lt;script&gt;alert(&#39;x&#39;)&lt;/script&gt;" in html
    assert "&lt;script&gt;evil&lt;/script&gt;.toml" in html
    page = parse_page(html)
    assert not [a for tag, a in page.attrs if tag == "img" and a.get("src") == "x"]


def test_missing_pdf_backend(tmp_path, cached_collect, monkeypatch):
    out = tmp_path / "out"
    out.mkdir()
    (out / "report.pdf").write_bytes(b"stale")
    real_import = builtins.__import__

    def fake_import(name, *args, **kwargs):
        if name == "weasyprint" or name.startswith("weasyprint."):
            raise OSError("cannot load library 'libpango-1.0-0'")
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", fake_import)
    with pytest.raises(PDFBackendError) as caught:
        build_report(load_config(None), out)
    message = str(caught.value)
    assert "apt-get install libpango-1.0-0 libpangoft2-1.0-0" in message
    assert "pip install weasyprint" in message
    assert "libpango-1.0-0'" in message  # the original cause is named
    assert (out / "report.html").stat().st_size > 1000
    _strict_json((out / "results.json").read_text(encoding="utf-8"))
    assert not (out / "report.pdf").exists()


def test_out_dir_validation(tmp_path, cached_collect):
    file_path = tmp_path / "a-file"
    file_path.write_text("x")
    with pytest.raises(ValueError, match="not a directory"):
        build_report(load_config(None), file_path)
    with pytest.raises(ValueError, match="cannot be created"):
        build_report(load_config(None), file_path / "sub" / "out")
    with pytest.raises(ValueError, match="formats"):
        build_report(load_config(None), tmp_path / "x", formats=("docx",))
    assert not (tmp_path / "x").exists()


def test_git_revision_read():
    revision = provenance_module._git("rev-parse", "HEAD")
    assert revision is None or re.fullmatch(r"[0-9a-f]{40}", revision)


def test_robustness_timings_not_reported(results):
    assert "robustness" in results
    assert "timings" not in results["robustness"] and "draws" not in results["robustness"]


def test_bad_source_date_epoch(tmp_path, monkeypatch):
    config = load_config(None)  # loading checks it too (test_faults.py); here the provenance
    monkeypatch.setenv("SOURCE_DATE_EPOCH", "yesterday")
    with pytest.raises(provenance_module.ProvenanceError, match="SOURCE_DATE_EPOCH"):
        provenance_module.provenance(config)


def test_format_number():
    assert format_number(None) == "—"
    assert format_number(float("nan")) == "—"
    assert format_number(8.85) == "8.85"
    assert format_number(18.0) == "18"
    assert format_number(80) == "80"
    assert format_number(-0.0024904605) == "−0.00249"
    assert format_number(1.3807e-9) == "1.381e-9"  # one formatter: compact exponent
    assert format_number(True) == "yes"
    assert format_number(float("inf")) == "∞"


def test_failed_section_shown_and_numbering_kept(tmp_path, monkeypatch):
    """A controller that raises: its figure is FAILED, the others keep their numbers."""
    import quadanalysis.report as report_module
    import quadanalysis.study as study
    from quadanalysis.runs import Runner

    real = Runner.run

    def flaky(self, controller, scenario, **kw):
        if controller == "mpc":
            raise RuntimeError("solver exploded <b>")
        return real(self, controller, scenario, **kw)

    monkeypatch.setenv("SOURCE_DATE_EPOCH", EPOCH)
    monkeypatch.setattr(Runner, "run", flaky)
    monkeypatch.setattr(study, "stability_evidence", lambda runner=None: 1 / 0)
    # in this process: the report's workers would not see the stand-ins (that a worker's
    # failure shows the same way: tests/test_study.py)
    monkeypatch.setattr(report_module, "_start_pool", lambda: None)
    config = parse_config(LIGHT_CONFIG + "[report]\nrobustness = false\n")
    result = build_report(config, tmp_path / "out", formats=("html",))
    assert "stability" in result["failed_sections"] and "runs" in result["failed_sections"]
    assert "fig5" in result["failed_figures"] and "fig8" in result["failed_figures"]
    html = (tmp_path / "out" / "report.html").read_text(encoding="utf-8")
    page = parse_page(html)
    paper = [c for c in page.captions if re.match(r"Fig\. [3-9]\.", c)]
    assert len(paper) == 7
    assert all(c.startswith(e) for c, e in zip(paper, PAPER_CAPTIONS, strict=True))
    assert "FAILED: Fig. 5 could not be drawn" in " ".join(" ".join(page.text).split())
    assert "solver exploded &lt;b&gt;" in html
    assert "FAILED: the stability evidence" in html and "ZeroDivisionError" in html
    assert not (tmp_path / "out" / "figures" / "fig5.png").exists()
    assert (tmp_path / "out" / "figures" / "fig6.png").exists()


def test_every_claim_criterion_reads_keys_the_report_computes(results):
    """A typo in a claims.toml path would leave a claim silently "not evaluated"."""
    unresolved = [
        (claim["id"], criterion["expression"] if "expression" in criterion else criterion)
        for claim in results["claims"]
        for criterion in claim["criteria"]
        if criterion["status"] == "not evaluated"
    ]
    assert unresolved == []
    assert {claim["verdict"] for claim in results["claims"]} <= {
        "reproduced",
        "partly",
        "contradicted",
    }
    assert all(not claim["text_errors"] for claim in results["claims"])


def test_quotes_are_shown_without_latex(results, html):
    for claim in results["claims"]:
        assert "$" not in claim["quote"] and "\\times" not in claim["quote"]
    assert "2.04 × 10⁴" in html


def test_pdf_bytes_do_not_depend_on_the_clock(monkeypatch):
    """The embedded font subsets carry a timestamp unless SOURCE_DATE_EPOCH is pinned while
    rendering; two builds at different times must still give the same PDF."""
    import time

    from quadanalysis.report import render_pdf

    monkeypatch.delenv("SOURCE_DATE_EPOCH", raising=False)
    html = "<!DOCTYPE html><html><body><p>Fig. 3. Open loop system response</p></body></html>"
    monkeypatch.setattr(time, "time", lambda: 1.0e9)
    first = render_pdf(html)
    monkeypatch.setattr(time, "time", lambda: 1.5e9)
    second = render_pdf(html)
    assert first == second
    assert "SOURCE_DATE_EPOCH" not in __import__("os").environ


#: ``python -m quadanalysis`` with the git revision pinned as in the shared build
#: (:func:`report_pages.fake_git`; its ``git log`` gives the commit time, EPOCH).
PINNED_GIT_CLI = """
import runpy, sys
sys.path.insert(0, sys.argv.pop(1))
import quadanalysis.provenance
from report_pages import fake_git
quadanalysis.provenance._git = fake_git
runpy.run_module("quadanalysis", run_name="__main__", alter_sys=True)
"""


def test_two_command_line_builds_are_byte_identical(light_report, tmp_path):
    """Two separate processes (own hash seeds, own clocks) give the same files: what two runs
    of `make report` do. One is the shared build (this process, SOURCE_DATE_EPOCH set); the
    other is `python -m quadanalysis report` in a process of its own without SOURCE_DATE_EPOCH
    or PYTHONHASHSEED, whose epoch comes from the commit time (the same EPOCH: both see the
    pinned git revision, so a commit made while the suite runs changes neither), from the same
    config file."""
    import os
    import subprocess
    import sys

    env = {k: v for k, v in os.environ.items() if k not in ("SOURCE_DATE_EPOCH", "PYTHONHASHSEED")}
    out = tmp_path / "cli"
    tests_dir = str(Path(__file__).resolve().parent)
    done = subprocess.run(
        [sys.executable, "-c", PINNED_GIT_CLI, tests_dir,
         "report", "--config", str(light_report.config), "--out", str(out), "--quiet"],
        env=env,
        capture_output=True,
        text=True,
        check=False,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    outputs = [light_report.out, out]
    first = sorted(p.relative_to(outputs[0]) for p in outputs[0].rglob("*") if p.is_file())
    second = sorted(p.relative_to(outputs[1]) for p in outputs[1].rglob("*") if p.is_file())
    assert first == second and len(first) > 20
    for relative in first:
        assert (outputs[0] / relative).read_bytes() == (outputs[1] / relative).read_bytes(), (
            relative
        )


# --------------------------------------------------------------------------------------------
# proofreading
# --------------------------------------------------------------------------------------------

#: Slips found in earlier reports; none may come back.
KNOWN_SLIPS = (
    'small.".',
    "with SMC The SMC",
    "(U1 = 0) (U1 = 0 N)",
    "our assumption, source: our assumption",
    "0.001 s and 0.001 s",
    "Eq. (22): Eq. (22)",
    "oversho ot",
    "V' <=",
    "w -> inf",
    "Build date",
    "reaching-time bound",
)


def _reader_text(html: str) -> str:
    """The report as a reader reads it: no style, code, preformatted text or details, tags
    removed (inline tags without a space, so that words stay whole)."""
    body = re.sub(r"<(style|code|pre|details)\b.*?</\1>", " ", html, flags=re.S)
    body = re.sub(r"</?(a|strong|em|span|sub|sup|code)\b[^>]*>", "", body)
    body = re.sub(r"<[^>]+>", " \n ", body)
    import html as html_module

    return html_module.unescape(body)


def _prose(html: str) -> list[str]:
    """The running text: paragraphs, list items, captions, quotes and headings (not cells)."""
    text = _reader_text(re.sub(r"<table\b.*?</table>", " ", html, flags=re.S))
    return [" ".join(chunk.split()) for chunk in text.split("\n") if chunk.strip()]


def test_no_known_slips(html, pdf_text):
    text = " ".join(_reader_text(html).split())
    pdf = " ".join(pdf_text)
    for slip in KNOWN_SLIPS:
        assert slip not in text, slip
        assert slip not in pdf, slip


def test_no_doubled_words_or_phrases(html):
    for chunk in _prose(html):
        # a word said twice in a row ("the the", "it it"), across a comma too
        match = re.search(r"\b([A-Za-z]{2,})(?:\s+|,\s+)\1\b", chunk, re.I)
        assert match is None, (match.group(0) if match else None, chunk)
        # a phrase of two to four words said twice in a row
        match = re.search(r"\b((?:\w+\W+){1,3}\w+)\W+\1\b", chunk)
        assert match is None, (match.group(0) if match else None, chunk)


def test_no_duplicated_parentheticals(html):
    text = " ".join(_reader_text(html).split())
    # "(U1 = 0) (U1 = 0 N)": two brackets in a row that start alike
    for match in re.finditer(r"\(([^()]{2,})\)\s*\(([^()]{2,})\)", text):
        first, second = match.group(1), match.group(2)
        assert first.split()[0] != second.split()[0], match.group(0)


def test_no_ascii_mathematics_in_prose(html):
    for chunk in _prose(html):
        for ascii_math in ("<=", ">=", "!=", "->", "V'", "^2", " inf ", "-eta", " deg "):
            assert ascii_math not in f" {chunk} ", (ascii_math, chunk)
        # a minus sign, not a hyphen, before a number
        assert not re.search(r"(?<![\w.−-])-\d", chunk), chunk


def test_no_ascii_mathematics_in_table_cells(html):
    body = re.sub(r"<(style|code|pre|details)\b.*?</\1>", " ", html, flags=re.S)
    cells = [" ".join(_reader_text(c).split())
             for c in re.findall(r"<t[dh]\b[^>]*>(.*?)</t[dh]>", body, flags=re.S)]  # fmt: skip
    assert len(cells) > 500
    for cell in cells:
        for ascii_math in ("<=", ">=", "!=", "->", "V'", "^2", "^3", " deg", "-eta"):
            assert ascii_math not in f" {cell} ", (ascii_math, cell)
        assert not re.search(r"(?<![\w.−-])-\d", cell), cell
        # Greek letters as letters, not spelled out (identifiers such as phi0 aside)
        assert not re.search(r"\b(phi|theta|psi|alpha|Omega|omega|eta)\b", cell), cell


def test_explanations_computed_in_the_run(results):
    """No typed number survives in an explanation: every one appears among the run's values
    (checked on the MPC sample time, which a config can change)."""
    dt = results["stability"]["mpc"]["dt"]
    text = " ".join(c["explanation"] for c in results["claims"])
    assert f"Δt = {dt:g} s" in text


_MAIN_PROCESS_PART = r"""
import pickle, sys
from quadanalysis import cli, report
from quadanalysis.figures.study_figures import plan_figures

with open(sys.argv[1], "rb") as stream:
    study = pickle.load(stream)
planned = plan_figures(study)
pickle.dumps([p.draw for p in planned])  # what goes to the workers
entries = {p.key: {"status": "ok", "files": {}} for p in planned}
report.results_data(study, entries)
from quadanalysis import xval

xval.rotorpy_available()  # the study asks, in this process, whether to cross-check
heavy = ("scipy.signal", "scipy.optimize", "scipy.integrate", "scipy.spatial")
print(" ".join(sorted(m for m in sys.modules if m.split(".")[0] == "control"
                      or m.startswith(heavy))))
"""


def test_the_main_process_never_imports_python_control(light_report, tmp_path):
    """What the report's main process does with a study computed on the workers (its
    stability evidence unpickled, the figures planned and sent, results.json assembled, the
    cross-check asked for) needs no python-control: its import (with scipy.signal, about
    1 s) stays on the workers, and so do scipy.optimize (the margins' refinement, 0.4 s)
    and scipy.integrate and scipy.spatial (the cross-check's, 0.4 s)."""
    import pickle
    import subprocess
    import sys

    path = tmp_path / "study.pickle"
    path.write_bytes(pickle.dumps(light_report.study))
    done = subprocess.run(
        [sys.executable, "-c", _MAIN_PROCESS_PART, str(path)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout.split() == []
