"""The study report (server.experimenter.report): statistics against hand-computed values on a
small fixed data set, the questionnaire item by item, and the dashboard's report routes."""

from __future__ import annotations

import io
import math
import zipfile
from types import SimpleNamespace

import pytest

from server.core.settings import Settings
from server.experimenter import report, results
from tests.utils.admin import BEARER, admin_client, create_study, run_participant

pytestmark = pytest.mark.filterwarnings("ignore::RuntimeWarning")


def _run(cond: str, success: int | None, pid: int, pos: int = 0,
         status: str = "finished") -> results.RunData:
    return results.RunData(
        run_id=pid * 10 + pos, participant_id=pid, condition=cond, position=pos, target_index=0,
        status=status, end_reason="success" if success else "max_iterations",
        max_iterations=10, first_success_iteration=success, distances=[0.5])


def test_first_success_by_hand() -> None:
    runs = [_run("signed", 3, 1), _run("signed", None, 2), _run("signed", 5, 3),
            _run("unsigned", 2, 1, 1), _run("signed", 1, 4, status="active")]
    fs = report.first_success("signed", runs, 10)
    assert fs.iterations == [3, 11, 5]  # no success: maximum + 1; the active run left out
    assert fs.mean == pytest.approx(19 / 3)
    assert fs.sd == pytest.approx(math.sqrt(((3 - 19 / 3) ** 2 + (11 - 19 / 3) ** 2
                                             + (5 - 19 / 3) ** 2) / 2))
    assert fs.median == 5 and fs.worst == 11 and fs.censored == 1
    assert fs.share_within_max == pytest.approx(2 / 3)
    assert fs.worst_text() == "none within 10"
    assert report.first_success("unsigned", runs, 10).worst_text() == "2"


def test_paired_comparison_by_hand() -> None:
    # differences 2, -1, 4, 3, 0: the zero is dropped; |d| ranks 2→2, 1→1, 4→4, 3→3
    pairs = [(5.0, 3.0), (4.0, 5.0), (9.0, 5.0), (6.0, 3.0), (7.0, 7.0)]
    c = report.paired_comparison("unsigned", "signed", pairs)
    assert c.differences == [2.0, -1.0, 4.0, 3.0, 0.0] and c.n == 5
    assert c.mean == pytest.approx(1.6) and c.median == 2.0
    assert c.rank_biserial == pytest.approx((9 - 1) / 10)  # W+ = 2 + 4 + 3, W- = 1
    assert c.wilcoxon_statistic == 1.0
    assert c.p == pytest.approx(4 / 16)  # exact: W- ≤ 1 in 2 of 16 sign patterns, two-sided
    assert c.ci_low is not None and c.ci_high is not None
    assert -1.0 <= c.ci_low < 1.6 < c.ci_high <= 4.0
    again = report.paired_comparison("unsigned", "signed", pairs)
    assert (again.ci_low, again.ci_high) == (c.ci_low, c.ci_high)  # seeded
    # too few pairs or only zeros: no test
    assert report.paired_comparison("a", "b", [(3.0, 1.0)]).p is None
    none = report.paired_comparison("a", "b", [(2.0, 2.0), (4.0, 4.0)])
    assert none.p is None and none.rank_biserial is None and none.mean == 0


def test_questionnaire_item_by_item() -> None:
    questions = [SimpleNamespace(id="easy", text="Easy?", kind="scale"),
                 SimpleNamespace(id="which", text="Which?", kind="choice"),
                 SimpleNamespace(id="more", text="More?", kind="text")]
    answers = [{"easy": 4, "which": "stars", "more": "fine"}, {"easy": 2, "which": "buttons"},
               {"easy": 5, "which": "stars", "more": " fine "}, None, {"easy": ""}]
    items = {q["id"]: q for q in report.questionnaire_summary(questions, answers)}
    assert items["easy"]["n"] == 3 and items["easy"]["mean"] == pytest.approx(11 / 3)
    assert items["easy"]["median"] == 4 and items["easy"]["counts"] == {2: 1, 4: 1, 5: 1}
    assert items["which"]["counts"] == {"stars": 2, "buttons": 1}
    assert items["more"]["n"] == 2 and items["more"]["counts"] == {"fine": 2}


def test_report_routes_draw_serve_and_zip(settings: Settings) -> None:
    with admin_client(settings) as c:
        create_study(c, "rep", max_iterations=6)
        for k in range(3):
            run_participant(c, "rep", succeed_at={0: 2 + k, 1: None})
        assert c.get("/api/admin/studies/rep/report/fig2_distance.png",
                     headers=BEARER).status_code == 404  # not made yet
        made = c.get("/api/admin/studies/rep/report", headers=BEARER)
        assert made.status_code == 200, made.text
        body = made.json()
        assert body["figures"] == [f"{n}.png" for n in report.FIGURE_NAMES]
        assert "report.md" in body["files"] and len(body["files"]) == 9
        png = c.get("/api/admin/studies/rep/report/fig5_first_success.png", headers=BEARER)
        assert png.status_code == 200 and png.headers["content-type"] == "image/png"
        assert png.content[:8] == b"\x89PNG\r\n\x1a\n"
        svg = c.get("/api/admin/studies/rep/report/participants.svg", headers=BEARER)
        assert svg.headers["content-type"].startswith("image/svg+xml") and b"<svg" in svg.content
        md = c.get("/api/admin/studies/rep/report/report.md", headers=BEARER).text
        assert "3 participants counted" in md and "3 finished" in md
        z = c.get("/api/admin/studies/rep/report.zip", headers=BEARER)
        assert z.status_code == 200 and z.headers["content-type"] == "application/zip"
        names = zipfile.ZipFile(io.BytesIO(z.content)).namelist()
        assert sorted(names) == sorted(body["files"])
        assert c.get("/api/admin/studies/rep/report/other.txt",
                     headers=BEARER).status_code == 422
        assert c.get("/api/admin/studies/nope/report", headers=BEARER).status_code == 404
        assert c.get("/api/admin/studies/rep/report.zip").status_code == 401
