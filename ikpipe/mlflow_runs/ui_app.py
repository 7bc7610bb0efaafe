"""The app ``ikpipe ui`` serves (``mlflow server --app-name ikpipe``): MLflow's own server, whose UI page
opens a study the way :mod:`.ui`'s links do.

MLflow 3's UI (3.18) shows GenAI pages until the browser's user switches to model training: it keeps
that choice in the browser (local storage ``mlflow.workflowType_v1``, GenAI when unset) and does not
read the experiment's ``mlflow.experimentKind`` tag for it (``useExperimentKind`` in
``ExperimentKindUtils.ts``: ``shouldEnableWorkflowBasedNavigation()`` is always true); a click on an
experiment in its list opens the experiment with that stored choice, and with the runs table sorted by
creation time. No server setting changes either. So the page this app serves carries a short script
(:data:`LANDING_SCRIPT`) that runs before MLflow's: it makes model training the choice of a browser
that has made none, and turns a click on an experiment's name in the list into the link of its ranked
runs table (:func:`.ui.runs_table_links`). Everything else is MLflow's server unchanged.
"""

from __future__ import annotations

import functools
import json
from pathlib import Path

from flask import Response
from mlflow.server import app as flask_app
from mlflow.server.fastapi_app import app

from .experiments import RUNS_VIEW
from .ui import WORKFLOW

LANDING_SCRIPT = """<script>
(function () {
  var key = "mlflow.workflowType_v1";
  try {
    if (window.localStorage.getItem(key) === null) window.localStorage.setItem(key, JSON.stringify(%(workflow)s));
  } catch (error) { /* storage disabled: MLflow's own default applies */ }
  window.addEventListener("click", function (event) {
    var link = event.target.closest ? event.target.closest("a[href]") : null;
    var match = link ? /^#\\/experiments\\/(\\d+)$/.exec(link.getAttribute("href")) : null;
    if (!match || event.button !== 0 || event.metaKey || event.ctrlKey || event.shiftKey || event.altKey) return;
    event.preventDefault();
    event.stopPropagation();
    window.location.hash = "/experiments/" + match[1] + "/runs?" + %(query)s;
  }, true);
})();
</script>"""
"""Run first in the UI page: the model-training workflow where the browser has no choice stored, and an
experiment's name in the list (a plain click) opening its runs table ranked by ikpipe's saved view."""


@functools.cache
def landing_page() -> str:
    """MLflow's ``index.html`` with :data:`LANDING_SCRIPT` first in its head."""
    page = (Path(flask_app.static_folder) / "index.html").read_text(encoding="utf-8")
    script = LANDING_SCRIPT % {"workflow": json.dumps(WORKFLOW),
                               "query": json.dumps(f"workflowType={WORKFLOW}&viewStateShareKey={RUNS_VIEW}")}
    return page.replace("<head>", "<head>" + script, 1)


def _serve_landing_page():
    return Response(landing_page(), mimetype="text/html")


# MLflow's route for its UI page is the view "serve"; the FastAPI app uvicorn runs dispatches to it
flask_app.view_functions["serve"] = _serve_landing_page

__all__ = ["app"]
