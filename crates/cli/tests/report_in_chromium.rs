//! `softctl reproduce --quick` writes a report a browser can show offline: every `<img>` of
//! index.html loads (naturalWidth > 0), every `<table>` has body rows, every section and
//! every figure of the paper's results is there, nothing points off the machine, and
//! summary.json holds every table. A full-page screenshot is kept as
//! `target/artifacts/report.png`.

#[path = "common/chromium.rs"]
mod chromium;
mod common;

use std::process::Stdio;
use std::time::Duration;

use serde_json::{Value, json};

#[test]
fn quick_report_loads_every_figure_and_table_in_chromium() {
    let scratch = common::Scratch::new("report-chromium");
    let out = scratch.join("report");
    let child = common::softctl(["reproduce", "--quick", "--quiet", "--out"])
        .arg(&out)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("cannot start softctl reproduce");
    let run = common::output_bounded(child, Duration::from_secs(600));
    assert!(run.status.success(), "{}", common::show(&run));
    let stderr = String::from_utf8_lossy(&run.stderr);
    // one timing line per stage
    for i in 1..=8 {
        assert!(stderr.contains(&format!("[{i}/8] ")), "{stderr}");
    }

    // summary.json: every table
    let summary: Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    let len = |v: &Value| v.as_array().map_or(0, Vec::len);
    assert_eq!(len(&summary["identify"]["table1"]), 4);
    for row in summary["identify"]["table1"].as_array().unwrap() {
        assert!(row["total"]["ours"].is_number() && row["total"]["paper"].is_number());
    }
    assert_eq!(
        summary["identify"]["rho_A_tr2_vs_paper"]["paper"],
        json!(0.954)
    );
    assert!(summary["identify"]["workspace_vs_paper"]["z"]["delta"].is_number());
    assert_eq!(len(&summary["table2"]), 5);
    assert!(summary["table2"][0]["rmse_true_mm"].is_number());
    assert_eq!(len(&summary["table3"]), 3);
    assert_eq!(len(&summary["stability"]["paper_magnitudes"]), 3);
    assert_eq!(len(&summary["interactive"]["user_motion"]), 2);
    assert_eq!(len(&summary["interactive"]["obstacle"]), 2);
    assert_eq!(len(&summary["stages"]), 8);
    assert_eq!(summary["plan"]["quick"], json!(true));
    assert_eq!(summary["seeds"]["trials"], json!([1]));
    assert!(
        summary["software"]
            .as_str()
            .unwrap()
            .starts_with("softctl ")
    );
    // the raw logs beside it
    for f in [
        "README.md",
        "data/staircase.csv",
        "stability/screening.csv",
        "runs/table2_helix_10/log.csv",
        "runs/obstacle_circle/log.csv",
    ] {
        assert!(out.join(f).exists(), "{f} missing");
    }

    // the page in a browser
    let (_chrome, mut cdp) = chromium::launch(&scratch.join("profile"), 1300, 1000);
    let url = format!("file://{}", out.join("index.html").display());
    cdp.call("Page.navigate", json!({ "url": url }));
    cdp.wait_for(
        "document.readyState === 'complete' && [...document.images].every(i => i.complete)",
        Duration::from_secs(60),
    );
    let images = cdp
        .eval("[...document.images].map(i => ({src: i.getAttribute('src'), w: i.naturalWidth}))");
    let images = images.as_array().unwrap();
    assert!(images.len() >= 24, "only {} images", images.len());
    for i in images {
        assert!(
            i["w"].as_f64().unwrap() > 0.0,
            "image {} did not load",
            i["src"]
        );
    }
    let tables = cdp.eval(
        "[...document.querySelectorAll('table')].map(t => t.tBodies.length ? t.tBodies[0].rows.length : 0)",
    );
    let tables = tables.as_array().unwrap();
    assert!(tables.len() >= 12, "only {} tables", tables.len());
    for (k, n) in tables.iter().enumerate() {
        assert!(n.as_u64().unwrap() > 0, "table {k} has no body rows");
    }
    // every section and every figure of the results
    let ids = cdp.eval("[...document.querySelectorAll('section')].map(s => s.id)");
    for id in [
        "run",
        "differences",
        "training",
        "table1",
        "residual",
        "workspace",
        "table2",
        "table3",
        "stability",
        "screening",
        "user-motion",
        "obstacle",
        "beyond",
        "files",
    ] {
        assert!(
            ids.as_array().unwrap().contains(&json!(id)),
            "no section {id}: {ids}"
        );
    }
    let captions = cdp
        .eval("[...document.querySelectorAll('figcaption')].map(c => c.textContent).join('\\n')");
    let captions = captions.as_str().unwrap();
    for fig in [
        "Fig. 2", "Fig. 4", "Fig. 7", "Fig. 8", "Fig. 9", "Fig. 10", "Fig. 11",
    ] {
        assert!(
            [format!("{fig}("), format!("{fig}:"), format!("{fig} (")]
                .iter()
                .any(|f| captions.contains(f.as_str())),
            "no {fig} in the captions:\n{captions}"
        );
    }
    // offline: no stylesheet, script or image from elsewhere, links stay beside the page
    let external = cdp.eval(
        "[...document.querySelectorAll('[src],[href]')].map(e => e.getAttribute('src') || e.getAttribute('href')).filter(u => /^[a-z]+:|^\\/\\//i.test(u))",
    );
    assert_eq!(external, json!([]), "references off the page's folder");
    assert_eq!(cdp.eval("document.scripts.length"), json!(0));
    // the quick run says what it reduced
    let text = cdp.eval("document.body.innerText");
    let text = text.as_str().unwrap();
    assert!(
        text.contains("Reduced run"),
        "the page does not say it is reduced"
    );
    assert!(text.contains("Where the simulation differs from the paper"));

    let png = cdp.screenshot(true);
    let dir = chromium::artifacts_dir();
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(dir.join("report.png"), &png).unwrap();
    eprintln!("screenshot: {}", dir.join("report.png").display());
}
