"""`vtbench objects`: list, show and fetch object models."""

from __future__ import annotations

import typer

from vtbench.cli.console import progress_bar


def register(app: typer.Typer) -> None:
    sub = typer.Typer(help="Object models: the procedural stand-ins, YCB folders and downloads.", no_args_is_help=True)
    app.add_typer(sub, name="objects")

    @sub.command("list", help="List the objects in the registry (stand-ins and fetched YCB models).")
    def objects_list() -> None:
        from rich.console import Console
        from rich.table import Table

        from vtbench.errors import VtbenchError
        from vtbench.objects import get_object, list_objects

        console = Console()
        wide = console.width >= 100
        table = Table(title="vtbench objects")
        table.add_column("name", no_wrap=True)
        table.add_column("source", no_wrap=True)
        table.add_column("extents (cm)", no_wrap=True)
        table.add_column("triangles", no_wrap=True, justify="right")
        table.add_column("cached?", no_wrap=True)
        if wide:
            table.add_column("notes")
        for info in list_objects():
            note = info.paper_name or info.description
            if info.source == "procedural":
                note = f"stand-in, {note}"
            elif not info.available:
                note = f"{note}; not fetched"
            ext, tris = "-", "-"
            if info.available:
                try:
                    m = get_object(info.name)
                    ext = " x ".join(f"{x * 100:.1f}" for x in m.extents)
                    tris = str(m.n_triangles)
                except VtbenchError as e:
                    note = f"unusable: {e}"
            cached = "yes" if info.cached else ("n/a" if info.source == "procedural" else "no")
            table.add_row(info.name, info.source, ext, tris, cached, *([note] if wide else []))
        console.print(table)

    @sub.command("show", help="Dimensions, mesh and texture facts and SIFT keypoint counts of an object.")
    def objects_show(
        name: str = typer.Argument(..., help="Registry name (cracker_box, chips_can, 003_cracker_box, ...) or model folder."),
        as_json: bool = typer.Option(False, "--json", help="Print JSON instead of a table."),
        render: str = typer.Option(None, "--render", help="Save a tiled 2x2 rendered preview to this PNG."),
        distance: float = typer.Option(0.5, "--distance", help="Camera distance of the views (m)."),
    ) -> None:
        import json
        from pathlib import Path

        import cv2
        from rich.console import Console
        from rich.table import Table

        from vtbench.errors import VtbenchError
        from vtbench.objects import get_object
        from vtbench.objects.views import render_views, sift_count, tile

        if not distance > 0:
            raise VtbenchError(f"--distance must be > 0 m, got {distance}")
        if render:
            from vtbench.io.atomic import check_writable_file

            check_writable_file(Path(render), "--render")  # before rendering
        m = get_object(name)
        info = m.info()
        try:
            info["watertight"] = bool(m.trimesh().is_watertight)
        except VtbenchError:
            info["watertight"] = False
        rep = render_views(m, distance=distance)
        info["view_distance_m"] = distance
        info["sift_keypoints_view"] = rep.keypoints[0]
        info["sift_keypoints_views"] = rep.keypoints
        info["sift_keypoints_texture"] = sift_count(m.mesh.texture)
        if render:
            labels = [f"{m.name}  az {a:.0f} el {e:.0f}  {k} SIFT kp" for (a, e), k in zip(rep.views, rep.keypoints)]
            out = Path(render)
            out.parent.mkdir(parents=True, exist_ok=True)
            if not cv2.imwrite(str(out), tile(rep.images, 2, labels)):
                raise VtbenchError("cannot write the preview image (use a .png path)", out)
            info["render"] = str(out)
        if as_json:
            typer.echo(json.dumps(info, indent=2))
            return
        t = Table(title=f"object {m.name}", show_header=False)
        t.add_column("item")
        t.add_column("value")
        ex = info["extents_cm"]
        t.add_row("source", m.source + (f" ({m.model_dir})" if m.model_dir else ""))
        t.add_row("dimensions (cm)", f"{ex[0]:.1f} x {ex[1]:.1f} x {ex[2]:.1f}  (x, y, z)")
        t.add_row("diameter (cm)", f"{info['diameter_cm']:.2f}")
        t.add_row("triangles / vertices", f"{info['triangles']} / {info['vertices']}")
        t.add_row("watertight", "yes" if info["watertight"] else "NO")
        t.add_row("texture (px)", f"{info['texture_size'][0]} x {info['texture_size'][1]}")
        t.add_row("symmetric (ADD-S)", "yes" + (f", axis {tuple(info['symmetry_axis'])}" if info["symmetry_axis"] else "")
                  if m.symmetric else "no (ADD)")
        t.add_row(f"SIFT keypoints, 640x480 view at {distance} m",
                  f"{rep.keypoints[0]}  (all views: {', '.join(map(str, rep.keypoints))})")
        t.add_row("SIFT keypoints, texture image", str(info["sift_keypoints_texture"]))
        t.add_row("content hash", m.content_hash[:16] + "...")
        if render:
            t.add_row("preview", str(render))
        if m.credit:
            t.add_row("credit", m.credit)
        Console().print(t)

    @sub.command("convert", help="Write a model (OBJ, glTF/GLB or PLY; textured or coloured per vertex) as a "
                 "textured OBJ folder, optionally scaled (--scale 0.001 for a model in millimetres).")
    def objects_convert(
        src: str = typer.Argument(..., help="Model folder or mesh file."),
        out: str = typer.Argument(..., help="New folder for textured.obj, textured.mtl and the texture."),
        scale: float = typer.Option(1.0, "--scale", help="Multiply the vertices by this (0.001: mm -> m)."),
    ) -> None:
        from pathlib import Path

        from vtbench.io.atomic import check_writable_dir
        from vtbench.objects.ycb import convert_model

        check_writable_dir(Path(out), "the converted model")
        m = convert_model(src, out, scale=scale)
        ex = " x ".join(f"{x * 100:.1f}" for x in m.extents)
        typer.echo(f"wrote {out}: {m.n_triangles} triangles, {ex} cm; use it as --object-dir {out}")

    @sub.command("fetch", help="Download a YCB model (e.g. 003_cracker_box) into the cache.")
    def objects_fetch(
        name: str = typer.Argument(..., help="YCB id, e.g. 003_cracker_box or 001_chips_can."),
        base_url: str = typer.Option(None, "--base-url", help="YCB data URL (default: the YCB benchmark site)."),
        resolution: str = typer.Option("google_16k", "--resolution", help="google_16k, google_64k or google_512k."),
        force: bool = typer.Option(False, "--force", help="Download again even if cached."),
        sha256: str = typer.Option(None, "--sha256", help="The archive's known SHA256: a download that does not "
                                   "match is refused (without it the hash is computed and recorded in fetch.json)."),
    ) -> None:
        import re

        from rich.console import Console
        from rich.progress import (
            BarColumn,
            DownloadColumn,
            TaskID,
            TextColumn,
            TransferSpeedColumn,
        )

        from vtbench.errors import VtbenchError
        from vtbench.objects.fetch import DEFAULT_YCB_BASE, fetch_object, fetch_record

        if not re.fullmatch(r"[A-Za-z0-9][A-Za-z0-9_.-]*", name):
            raise VtbenchError(f"bad object name {name!r}: give a YCB id such as 003_cracker_box")
        from vtbench.objects.model import YCB_CREDIT
        from vtbench.objects.ycb import load_model_dir

        console = Console()
        with progress_bar(TextColumn("{task.description}"), BarColumn(), DownloadColumn(), TransferSpeedColumn(),
                          console=console, transient=True) as prog:
            tasks: dict[str, TaskID] = {}

            def progress(done: int, total: int | None, url: str) -> None:
                if url not in tasks:
                    tasks[url] = prog.add_task(url.rsplit("/", 1)[-1], total=total)
                prog.update(tasks[url], completed=done, total=total)

            path = fetch_object(name, base_url=base_url or DEFAULT_YCB_BASE, resolution=resolution,
                                force=force, progress=progress, sha256=sha256)
        m = load_model_dir(path, name=name)
        ex = " x ".join(f"{x * 100:.1f}" for x in m.extents)
        console.print(f"{name}: {path} ({m.n_triangles} triangles, {ex} cm); use it as --object {name}")
        rec = fetch_record(path)
        if rec:
            console.print(f"archive: {rec['url']} ({rec['bytes']} bytes, sha256 {rec['sha256']}"
                          f"{', checked' if rec.get('sha256_checked') else ''})", highlight=False, soft_wrap=True)
        console.print(f"credit: {YCB_CREDIT}")
