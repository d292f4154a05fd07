"""Self-contained HTML reports (``report.html``) of the jobs that write a ``report.md``.

One file per job, readable offline on a phone or a laptop: the figures are inlined (base64
PNG or SVG), the CSS and the few lines of vanilla JavaScript too; no request leaves the page.

* :mod:`.page`: the page builder (sections, tables, sortable tables, figures, embedded JSON);
* :mod:`.ab`: ``mcl ab`` (metrics, error over time, map with both paths and the mirrors, a
  scan scrubber with the raw and folded beams of a chosen scan);
* :mod:`.diagnose`: ``mcl diagnose`` (mismatch map, each finding with its evidence and
  held-out gain, residuals before / after);
* :mod:`.batch`: ``mcl batch`` (the results table, sortable, and the distributions).

Only numpy, Pillow and the standard library are needed; the jobs call these after their
figures are written.
"""

from .ab import ab_html, write_ab_html
from .batch import batch_html, write_batch_html
from .diagnose import diagnose_html, write_diagnose_html
from .page import Page

__all__ = ["Page", "ab_html", "write_ab_html", "diagnose_html", "write_diagnose_html",
           "batch_html", "write_batch_html"]
