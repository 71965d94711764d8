"""The survey's local Dask workers compute a record's fit inputs exactly as ``identify
fit`` does in its own process: the BLAS thread counts are this process's (Dask pins them
to one unless told otherwise), so the record's line estimates, a NumPy regression whose
sums OpenBLAS orders by its thread count, are the same to the bit."""

import os

import numpy as np
from helpers import ROOT

from identify.survey._run import BLAS_THREADS, _close, _connect

RECORD = ROOT / "identify" / "data" / "records" / "goes8_theta0_table5.csv"


def _record_lines(path: str):
    """The environment's BLAS thread counts and the record's lines (amplitudes, sigma), as
    a fit builds them (``identify.fit._problem.build_problem``)."""
    import os

    import numpy as np

    from identify.losses._lines import LineLoss, LineSettings, step_rate_of
    from identify.records import read_record, record_for_fit
    from identify.spacecraft import load_model

    raw = read_record(path)
    rec = record_for_fit(raw, fs_model_hz=100.0)
    sc = load_model("nominal", raw.theta_deg)
    loss = LineLoss.of_record(
        rec.attitude_urad, rec.fs_hz, step_rate_of(sc), LineSettings(), sensor=rec.sensor
    )
    env = {k: os.environ.get(k) for k in ("OMP_NUM_THREADS", "MKL_NUM_THREADS",
                                          "OPENBLAS_NUM_THREADS")}  # fmt: skip
    return env, np.asarray(loss.lines.amplitudes), np.asarray(loss.lines.sigma)


def test_a_local_worker_computes_the_records_lines_as_this_process_does():
    env_here, amp_here, sig_here = _record_lines(str(RECORD))
    client, cluster = _connect(None, 1, 1)
    try:
        (env_w, amp_w, sig_w) = client.submit(_record_lines, str(RECORD), pure=False).result()
    finally:
        _close(client, cluster)
    assert env_w == env_here == {k: os.environ.get(k) for k in BLAS_THREADS}
    np.testing.assert_array_equal(amp_w, amp_here)
    np.testing.assert_array_equal(sig_w, sig_here)
