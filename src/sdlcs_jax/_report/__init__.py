"""The static HTML verification report (`sdlcs report`, `sdlcs verify --report`), and the
schema of the JSON report files (`sdlcs verify --json`, `sdlcs check --json`).

Imports nothing heavy: matplotlib is loaded when a report is written.
"""

from ._check import write_check_report as write_check_report
from ._data import VERDICT_ORDER as VERDICT_ORDER
from ._figures import require_matplotlib as require_matplotlib
from ._records import CHECK_FORMAT as CHECK_FORMAT
from ._records import REPORT_FORMAT as REPORT_FORMAT
from ._records import VerifyRecord as VerifyRecord
from ._records import check_document as check_document
from ._records import verify_document as verify_document
from ._records import write_document as write_document
from ._write import REPORT_BANDS as REPORT_BANDS
from ._write import REPORT_KEEP as REPORT_KEEP
from ._write import ReportEntry as ReportEntry
from ._write import check_output_dir as check_output_dir
from ._write import report_sampling as report_sampling
from ._write import write_report as write_report
