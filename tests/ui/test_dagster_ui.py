"""Browser test of the Dagster UI: `dagster dev` on tmp folders, driven by headless Debian chromium via Playwright.

The server (webserver + daemon + code server) loads `tests.ui.ui_definitions`; the test finds every stage and
asset of the graph in the UI, launches `raw_video` for the tiny demo's partition through the launch dialog and
watches the run page until the run succeeds.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import dagster as dg
import pytest

import playwright.sync_api as playwright_api  # noqa: E402  (make test installs it; a missing one must fail)

from vlmimic_pipeline.defs.io_managers import BundleIOManager      # noqa: E402
from vlmimic_pipeline.definitions import defs                     # noqa: E402
from vlmimic_pipeline.io.ingest import video_partition_key          # noqa: E402

PROJECT_ROOT = Path(__file__).resolve().parents[2]
CHROMIUM = Path("/usr/bin/chromium")
CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                 "--disable-background-networking", "--disable-component-update", "--disable-sync"]
LOCATION = "vlmimic_ui"
SERVER_START_TIMEOUT_S = 60
RUN_TIMEOUT_S = 120
UI_TIMEOUT_MS = 30_000
SCREENSHOT_COPY = Path("/tmp/ui_screenshot.png")

ASSET_GRAPH = defs.resolve_asset_graph()
ASSET_GROUPS = sorted((key.to_user_string(), ASSET_GRAPH.get(key).group_name) for key in ASSET_GRAPH.get_all_asset_keys())
GROUPS = sorted({group for _, group in ASSET_GROUPS})



def free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


def graphql(url: str, query: str, variables: dict | None = None) -> dict:
    request = urllib.request.Request(f"{url}/graphql", data=json.dumps({"query": query, "variables": variables or {}}).encode(),
                                     headers={"Content-Type": "application/json"})
    with urllib.request.urlopen(request, timeout=5) as response:
        return json.load(response)["data"]


LOCATION_STATUS = "{ workspaceOrError { ... on Workspace { locationEntries { name loadStatus " \
                  "locationOrLoadError { __typename ... on PythonError { message } } } } } }"


def location_loaded(url: str) -> bool:
    """True once the code location is loaded; raises if it failed to load."""
    try:
        entries = graphql(url, LOCATION_STATUS)["workspaceOrError"]["locationEntries"]
    except OSError:         # not listening yet
        return False
    entry = next((e for e in entries if e["name"] == LOCATION), None)
    if entry is None or entry["loadStatus"] != "LOADED":
        return False
    if entry["locationOrLoadError"]["__typename"] == "PythonError":
        raise RuntimeError(f"code location failed to load: {entry['locationOrLoadError']['message']}")
    return True


def write_instance(home: Path) -> None:
    """The project's instance settings (queued runs, sqlite), with the storage folder spelled out."""
    home.mkdir(parents=True)
    (home / "dagster.yaml").write_text(f"""storage:
  sqlite:
    base_dir: {home}
run_coordinator:
  module: dagster.core.run_coordinator
  class: QueuedRunCoordinator
  config:
    max_concurrent_runs: 1
telemetry:
  enabled: false
""")


def stop_process_group(process: subprocess.Popen) -> None:
    """SIGTERM the whole group (webserver, daemon, code server, run workers); SIGKILL what outlives 20 s."""
    if process.poll() is None:
        os.killpg(process.pid, signal.SIGTERM)
        try:
            process.wait(timeout=20)
        except subprocess.TimeoutExpired:
            pass
    try:
        os.killpg(process.pid, signal.SIGKILL)      # stragglers of the group, if any
    except ProcessLookupError:
        pass
    process.wait(timeout=10)


@pytest.fixture(scope="module")
def ui_server(tiny_demos, tmp_path_factory):
    """`dagster dev` on 127.0.0.1 with a tmp DAGSTER_HOME and the demo's partition registered; its URL etc."""
    root = tmp_path_factory.mktemp("dagster_ui")
    demo = tiny_demos["put_block_on_plate"]
    library = root / "library"
    library.mkdir()
    shutil.copy(demo, library / demo.name)
    partition = video_partition_key(library / demo.name)
    home = root / "dagster_home"
    write_instance(home)
    with dg.DagsterInstance.from_config(str(home)) as instance:
        instance.add_dynamic_partitions("videos", [partition])
    workspace = root / "workspace.yaml"
    workspace.write_text(f"""load_from:
  - python_module:
      module_name: tests.ui.ui_definitions
      location_name: {LOCATION}
      working_directory: {PROJECT_ROOT}
""")
    port = free_port()
    env = {**os.environ, "DAGSTER_HOME": str(home), "VLMIMIC_UI_ROOT": str(root), "VLMIMIC_UI_LIBRARY": str(library),
           "DAGSTER_DISABLE_TELEMETRY": "1", "MLFLOW_DISABLE_TELEMETRY": "true", "DO_NOT_TRACK": "1"}
    log_path = root / "dagster_dev.log"
    dagster = Path(sys.executable).with_name("dagster")
    with open(log_path, "wb") as log:
        # background processes here ignore SIGTERM unless the default dispositions are restored
        process = subprocess.Popen(["env", "--default-signal=INT,TERM", str(dagster), "dev", "-w", str(workspace),
                                    "-h", "127.0.0.1", "-p", str(port)],
                                   cwd=root, env=env, stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
    url = f"http://127.0.0.1:{port}"
    try:
        deadline = time.monotonic() + SERVER_START_TIMEOUT_S
        while not location_loaded(url):
            if process.poll() is not None or time.monotonic() > deadline:
                raise RuntimeError(f"dagster dev did not come up:\n{log_path.read_text()[-3000:]}")
            time.sleep(0.25)
        yield {"url": url, "partition": partition, "root": root, "log": log_path}
    finally:
        stop_process_group(process)


@pytest.fixture(scope="module")
def browser(tmp_path_factory):
    """A persistent chromium context on a fresh profile folder (Playwright passes the profile as --user-data-dir)."""
    profile = tmp_path_factory.mktemp("chromium_profile")
    with playwright_api.sync_playwright() as playwright:
        context = playwright.chromium.launch_persistent_context(
            str(profile), executable_path=str(CHROMIUM), headless=True, args=CHROMIUM_ARGS,
            viewport={"width": 1600, "height": 1800})
        context.set_default_timeout(UI_TIMEOUT_MS)
        yield context
        context.close()


def open_page(browser, url: str):
    page = browser.new_page()
    # the newsletter pop-up may cover the page at any time; dismiss it whenever it shows
    page.add_locator_handler(page.get_by_role("button", name="Skip"), lambda skip: skip.click())
    page.goto(url)
    return page


@pytest.fixture(scope="module")
def catalog_page(browser, ui_server):
    page = open_page(browser, f"{ui_server['url']}/assets")
    yield page
    page.close()


@pytest.fixture(scope="module")
def lineage_page(browser, ui_server):
    page = open_page(browser, f"{ui_server['url']}/asset-groups")
    yield page
    page.close()


@pytest.mark.parametrize("asset, group", ASSET_GROUPS)
def test_catalog_lists_asset_in_its_stage(catalog_page, asset, group):
    expect = playwright_api.expect
    expect(catalog_page.locator(f'a[href="/assets/{asset}"]').first).to_be_visible()
    # the row's group column links to the asset inside its group's lineage
    expect(catalog_page.locator(f"a[href='/asset-groups~group%3A\"{group}\"/{asset}']")).to_have_text(group)


@pytest.mark.parametrize("group", GROUPS)
def test_lineage_shows_stage(lineage_page, group):
    playwright_api.expect(lineage_page.get_by_text(group, exact=True).first).to_be_visible()


RUN_STATUS = "query($id: ID!) { runOrError(runId: $id) { ... on Run { status } } }"


def test_materialise_raw_video_from_the_launch_dialog(browser, ui_server, tmp_path):
    partition = ui_server["partition"]
    page = open_page(browser, f"{ui_server['url']}/assets/raw_video")
    page.get_by_role("button").filter(has_text="Materialize").click()
    dialog_title = page.get_by_text("Launch runs to materialize raw_video", exact=True)
    dialog_title.wait_for()
    # the newsletter pop-up's handler may close the partition list under the click: open it again
    for attempt in range(4):
        page.get_by_text("Select a partition or create one").click()
        try:
            page.get_by_role("menuitem").filter(has_text=partition).click(timeout=8000)
            break
        except playwright_api.TimeoutError:
            if attempt == 3:
                raise
    dialog_title.click()                                   # closes the partition list, keeps the dialog
    page.get_by_role("button", name="Launch 1 run").click()

    run_link = page.get_by_role("link", name="View", exact=True)      # in the "run launched" toast
    run_path = run_link.get_attribute("href")
    assert run_path.startswith("/runs/")
    page.goto(f"{ui_server['url']}{run_path}")
    playwright_api.expect(page.get_by_text(f"partition: {partition}")).to_be_visible()
    outcome = page.locator("[aria-label=run_success], [aria-label=run_failure], [aria-label=run_canceled]").first
    outcome.wait_for(timeout=RUN_TIMEOUT_S * 1000)
    page.screenshot(path=tmp_path / "run_page.png")
    shutil.copy(tmp_path / "run_page.png", SCREENSHOT_COPY)

    assert outcome.get_attribute("aria-label") == "run_success", ui_server["log"].read_text()[-3000:]
    status = page.evaluate("""async ([query, id]) => {
        const response = await fetch('/graphql', {method: 'POST', headers: {'Content-Type': 'application/json'},
                                                  body: JSON.stringify({query, variables: {id}})});
        return (await response.json()).data.runOrError.status; }""", [RUN_STATUS, run_path.removeprefix("/runs/")])
    assert status == "SUCCESS"
    store = BundleIOManager(root=str(ui_server["root"] / "artifacts"))
    assert store.bundle_folder(dg.AssetKey("raw_video"), partition).is_dir()
    page.close()
