"""The datasets ``vprbench datasets download`` knows: where each file comes from, how it is checked,
which layout it becomes, and under which name ``vprbench run --datasets NAME`` opens it.

Pure data (no I/O, nothing heavy imported): the dataset registry reads :func:`dataset_kinds` to
offer every entry as a named dataset. Each URL is the one the project that publishes the data
documents in its own download code (``url_origin`` says which file at which commit); each SHA-256
is published by that project or computed from a file we could read byte for byte (``sha256_origin``
says which). None of the archive digests is published anywhere we could read: such a file has
``sha256=None`` and the downloader refuses to unpack it until the user vouches for it
(``--trust-unverified``, which pins the digest it computed, or ``--sha256 FILE=HEX``). Never put a
digest here that was not computed from the exact bytes or read from the publisher.

Entries without files (``files == ()``) cannot be fetched without a login, a form or rsync: their
``manual`` text says where the data comes from and which folder to put it in; they are still named
datasets, opened from that folder.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

# Commits of the repositories the URLs and formats below were read from.
TUTORIAL = "stschubert/VPR_Tutorial@e071309301f7b360449700371a69242ed65cad80"
DOWNLOADER = "gmberton/VPR-datasets-downloader@2f886d53996d2a4cf549696c5e845c40d77da610"
DOWNLOADER_NORDLAND = "gmberton/VPR-datasets-downloader@3250f89 (download_nordland.py, removed in 3aa6613 on 2026-03-15)"
VPR_BENCH = "MubarizZaffar/VPR-Bench@77ad30f3684476717188c67d7f3f66be19f832af"
VPR_BENCH_RAW = "https://raw.githubusercontent.com/MubarizZaffar/VPR-Bench/77ad30f3684476717188c67d7f3f66be19f832af"
NOT_PUBLISHED = "not published (the publisher's own download code checks none)"
CHEMNITZ = "https://www.tu-chemnitz.de/etit/proaut/datasets/"
BOX = ("https://adelaideuniversity.app.box.com/index.php?rm=box_download_shared_file"
       "&shared_name=zkfk1akpbo5318fzqmtvlpp7030ex4up&file_id=")
CITE_TUTORIAL = ("Schubert, Neubert, Garg, Milford & Fischer, Visual Place Recognition: A Tutorial, "
                 "IEEE RAM 2024, doi:10.1109/MRA.2023.3310859")
CITE_BENCHMARK = ("Berton et al., Deep Visual Geo-Localization Benchmark, CVPR 2022 (VPR-datasets-downloader)")
CITE_VPR_BENCH = "Zaffar et al., VPR-Bench, IJCV 2021, doi:10.1007/s11263-021-01469-5"
CITE_NORDLAND = ("Sünderhauf, Neubert & Protzel, Are we there yet? Challenging SeqSLAM on a 3000 km journey "
                 "across all four seasons, ICRA 2013 workshop; footage NRK (Nordlandsbanen)")
LICENCE_NORDLAND = "CC BY 3.0 (NRK footage; stated in VPR-Bench datasets/Nordland/ReadMe.txt)"


@dataclass(frozen=True)
class RemoteFile:
    """One file of a dataset.

    Attributes:
        url: where it is fetched from (HTTP(S), no login).
        filename: its name in the downloads folder (one safe path component).
        sha256: its SHA-256 (hex) where known, else ``None`` (see the module docstring).
        sha256_origin: where the digest comes from, or why there is none.
        url_origin: the file and commit the URL was read from.
        unpack: an archive (zip, tar.*) to extract; else placed as it is.
    """

    url: str
    filename: str
    sha256: str | None
    sha256_origin: str
    url_origin: str
    unpack: bool = True


@dataclass(frozen=True)
class Entry:
    """A dataset vprbench can name: its files, layout and the parameters its named preset sets.

    Attributes:
        name: the name (``vprbench run --datasets NAME``, the folder under the data root).
        title: one line for ``vprbench datasets list``.
        kind: the layout it is read as: ``vpr-tutorial``, ``vpr-bench``, ``vpr-datasets-downloader``
            or ``folder`` (the registry's kinds).
        files: what is downloaded (empty: get it by hand, see ``manual``).
        convert: the name of the layout conversion in :mod:`.convert`.
        defaults: dataset parameters the named preset sets (the user's ``--set dataset.…`` wins).
        licence, citation, homepage: for the docs and ``vprbench datasets list``.
        manual: how to get the data without this downloader (always shown when it cannot).
        version: bumped when the conversion changes, so older downloads are redone.
    """

    name: str
    title: str
    kind: str
    files: tuple[RemoteFile, ...]
    convert: str
    defaults: dict[str, Any] = field(default_factory=dict)
    licence: str = ""
    citation: str = ""
    homepage: str = ""
    manual: str = ""
    version: int = 1

    @property
    def downloadable(self) -> bool:
        return bool(self.files)


def _tutorial(name: str, archive: str, title: str, folders: tuple[str, str], citation: str, convert: str,
              licence: str) -> Entry:
    return Entry(
        name, title, "vpr-tutorial",
        (RemoteFile(CHEMNITZ + archive, archive, None, NOT_PUBLISHED + ": VPR_Tutorial fetches it with urllib",
                    f"{TUTORIAL} datasets/load_dataset.py"),),
        convert, {"conditions": list(folders)}, licence, f"{citation}; {CITE_TUTORIAL}",
        "https://github.com/stschubert/VPR_Tutorial",
        f"download {CHEMNITZ + archive} and unzip it into the dataset folder ({folders[0]}/, {folders[1]}/"
        + (", GT.npz)" if convert == "tutorial_matrices" else "; vprbench writes GT.npz)"))


ENTRIES: tuple[Entry, ...] = (
    _tutorial("gardens-point", "GardensPoint_Walking.zip", "Gardens Point Walking, day_right → night_right "
              "(VPR_Tutorial's ground truth: GThard = same index, GTsoft ±8 frames)", ("day_right", "night_right"),
              "Glover, Day and Night, Left and Right, Zenodo 2014, doi:10.5281/zenodo.4590133; Chen et al., "
              "Convolutional neural network-based place recognition, arXiv:1411.1509", "gardens_point",
              "not stated by VPR_Tutorial (its code is GPL-3.0); see the Zenodo record 10.5281/zenodo.4590133"),
    _tutorial("stlucia-small", "StLucia_small.zip", "St Lucia (small, VPR_Tutorial's): 100909_0845 → 180809_1545, "
              "GT.npz (GThard, GTsoft)", ("100909_0845", "180809_1545"),
              "Milford & Wyeth, Mapping a Suburb With a Single Camera Using a Biologically Inspired SLAM System, "
              "IEEE T-RO 2008", "tutorial_matrices", "not stated by VPR_Tutorial"),
    _tutorial("sfu", "SFU.zip", "SFU (VPR_Tutorial's): dry → jan, GT.npz (GThard, GTsoft)", ("dry", "jan"),
              "the SFU data's authors (not named by VPR_Tutorial)", "tutorial_matrices", "not stated by VPR_Tutorial"),
    Entry(
        "sped", "SPED test (VPR-Bench's SPEDTEST: ref/ → query/, 607 queries, VPR-Bench ground truth)", "vpr-bench",
        (RemoteFile("https://surfdrive.surf.nl/files/index.php/s/sbZRXzYe3l0v67W/download?path=%2F&files=SPEDTEST.zip",
                    "SPEDTEST.zip", None, NOT_PUBLISHED + ": VPR-Bench's share lists no digests",
                    f"{DOWNLOADER} download_sped.py (the file of VPR-Bench's share)"),
         RemoteFile(f"{VPR_BENCH_RAW}/datasets/SPEDTEST/ground_truth_new.npy", "ground_truth_new.npy",
                    "4948ed660fb1c95904678c4ddb20b23aa81f1de5faff922c133ad64b116be865",
                    f"computed from the git blob datasets/SPEDTEST/ground_truth_new.npy at {VPR_BENCH}",
                    f"{VPR_BENCH} datasets/SPEDTEST/", unpack=False)),
        "vpr_bench_sped", {}, "not stated in VPR-Bench's datasets/SPEDTEST/ReadMe.txt (VPR-Bench's code: MIT)",
        "Chen et al., Learning context flexible attention model for long-term visual place recognition, IEEE RA-L "
        f"2018; {CITE_VPR_BENCH}", "https://github.com/MubarizZaffar/VPR-Bench",
        "download SPEDTEST.zip from https://surfdrive.surf.nl/files/index.php/s/sbZRXzYe3l0v67W, put its ref/ and "
        f"query/ in the dataset folder with {VPR_BENCH_RAW}/datasets/SPEDTEST/ground_truth_new.npy"),
    Entry(
        "amstertime", "AmsterTime: historical (query) vs modern (database) photos of Amsterdam, pairs by name "
        "(mock UTM 1 km apart, as VPR-datasets-downloader)", "vpr-datasets-downloader",
        (RemoteFile("https://data.4tu.nl/ndownloader/items/d2ee2551-986a-46bc-8540-b43f5b01ec4d/versions/4",
                    "amstertime-4tu-v4.zip", None, NOT_PUBLISHED + ": 4TU.ResearchData; the downloader checks none",
                    f"{DOWNLOADER} download_amstertime.py"),),
        "amstertime", {}, "see the 4TU.ResearchData record (not stated by VPR-datasets-downloader)",
        "Yildiz et al., AmsterTime: A Visual Place Recognition Benchmark Dataset for Severe Domain Shift, "
        f"arXiv:2203.16291; {CITE_BENCHMARK}", "https://github.com/gmberton/VPR-datasets-downloader",
        "run VPR-datasets-downloader's download_amstertime.py and move datasets/amstertime/images into the dataset folder"),
    Entry(
        "nordland-pnv", "Nordland summer → winter, Patch-NetVLAD's test split (cleanImageNames.txt; mock UTM "
        "2.38 m apart, so 25 m = ±10 frames, as VPR-datasets-downloader)", "vpr-datasets-downloader",
        (RemoteFile(BOX + "f_1424421870101", "summer.tar.gz", None, NOT_PUBLISHED, f"{DOWNLOADER_NORDLAND}"),
         RemoteFile(BOX + "f_1521702837314", "winter.tar.gz", None, NOT_PUBLISHED, f"{DOWNLOADER_NORDLAND}"),
         RemoteFile(BOX + "f_1424408901067", "cleanImageNames.txt", None,
                    NOT_PUBLISHED + " (py3_wget's test checks this file by POSIX cksum 1502666467, not SHA-256)",
                    f"{DOWNLOADER_NORDLAND}", unpack=False)),
        "nordland_pnv", {}, LICENCE_NORDLAND,
        f"{CITE_NORDLAND}; Hausler et al., Patch-NetVLAD, CVPR 2021 (the split); {CITE_BENCHMARK}",
        "https://github.com/gmberton/VPR-datasets-downloader",
        "rsync -rhz rsync://vandaldata.polito.it/sf_xl/VPR-datasets-downloader/nordland . and move "
        "nordland/images into the dataset folder (VPR-datasets-downloader's README)"),
    # --- no direct download: named datasets read from the folder the user fills
    Entry("nordland", "Nordland four seasons, MDFL protocol (17885 frames per season at 12 Hz, frame-aligned)",
          "folder", (), "", {}, LICENCE_NORDLAND, CITE_NORDLAND, "https://nrkbeta.no/2013/01/15/"
          "nordlandsbanen-minute-by-minute-season-by-season/",
          "no frame release of all four seasons with a direct URL was found: extract 17885 frames per season at "
          "12 Hz from NRK's four full-length videos into spring/ summer/ fall/ winter/ (same file names across "
          "seasons) in the dataset folder"),
    Entry("pitts30k", "Pittsburgh 30k test (VPR-datasets-downloader layout)", "vpr-datasets-downloader", (), "", {},
          "by permission of the authors", "Torii et al., Visual Place Recognition with Repetitive Structures, "
          "TPAMI 2015", "https://github.com/gmberton/VPR-datasets-downloader",
          "ask the Pittsburgh authors for the images, format them with VPR-datasets-downloader's format_pitts30k.py "
          "and move datasets/pitts30k/images into the dataset folder"),
    Entry("pitts250k", "Pittsburgh 250k test (VPR-datasets-downloader layout)", "vpr-datasets-downloader", (), "",
          {}, "by permission of the authors", "Torii et al., TPAMI 2015",
          "https://github.com/gmberton/VPR-datasets-downloader",
          "format with VPR-datasets-downloader's format_pitts250k.py and move datasets/pitts250k/images into the dataset folder"),
    Entry("msls-val", "Mapillary SLS validation (cph, sf; VPR-datasets-downloader layout, split val)",
          "vpr-datasets-downloader", (), "", {"split": "val"}, "Mapillary's terms (login needed)",
          "Warburg et al., Mapillary Street-Level Sequences, CVPR 2020", "https://www.mapillary.com/dataset/places",
          "log in at mapillary.com/dataset/places, download and format with VPR-datasets-downloader's "
          "format_mapillary.py, then move msls/val/database and msls/val/queries to images/val/ in the dataset folder"),
    Entry("tokyo247", "Tokyo 24/7 (VPR-datasets-downloader layout)", "vpr-datasets-downloader", (), "", {},
          "by permission of the authors", "Torii et al., 24/7 Place Recognition by View Synthesis, TPAMI 2018",
          "https://github.com/gmberton/VPR-datasets-downloader",
          "ask the authors for the database, format it with format_tokyo247.py and move datasets/tokyo247/images into the dataset folder"),
    Entry("st-lucia", "St Lucia (VPR-datasets-downloader's: first and last pass, frames 5 m apart)",
          "vpr-datasets-downloader", (), "", {}, "not stated by VPR-datasets-downloader",
          f"Milford & Wyeth, IEEE T-RO 2008; {CITE_BENCHMARK}", "https://github.com/gmberton/VPR-datasets-downloader",
          "rsync -rhz rsync://vandaldata.polito.it/sf_xl/VPR-datasets-downloader/st_lucia . and move "
          "st_lucia/images into the dataset folder"),
    Entry("eynsham", "Eynsham (VPR-datasets-downloader layout)", "vpr-datasets-downloader", (), "", {},
          "not stated by VPR-datasets-downloader", f"Cummins & Newman, FAB-MAP 2.0, RSS 2009; {CITE_BENCHMARK}",
          "https://github.com/gmberton/VPR-datasets-downloader",
          "rsync -rhz rsync://vandaldata.polito.it/sf_xl/VPR-datasets-downloader/eynsham . and move eynsham/images into the dataset folder"),
    Entry("svox", "SVOX (gallery → queries_night, queries_rain, …; VPR-datasets-downloader layout)",
          "vpr-datasets-downloader", (), "", {}, "not stated by VPR-datasets-downloader",
          "Berton et al., Adaptive-Attentive Geolocalization From Few Queries, WACV 2021",
          "https://github.com/gmberton/VPR-datasets-downloader",
          "run VPR-datasets-downloader's download_svox.py (Google Drive, through gdown) and move datasets/svox/images "
          "into the dataset folder"),
    Entry("san-francisco", "San Francisco Landmark (VPR-datasets-downloader layout)", "vpr-datasets-downloader", (),
          "", {}, "not stated by VPR-datasets-downloader", "Chen et al., City-scale landmark identification on mobile "
          "devices, CVPR 2011", "https://github.com/gmberton/VPR-datasets-downloader",
          "run VPR-datasets-downloader's download_san_francisco.py (139 archives from stacks.stanford.edu, converted "
          "with the utm package) and move datasets/san_francisco/images into the dataset folder"),
    Entry("nordland-vprbench", "Nordland as VPR-Bench packages it (ref/ → query/, VPR-Bench ground truth)",
          "vpr-bench", (), "", {}, LICENCE_NORDLAND, f"{CITE_NORDLAND}; {CITE_VPR_BENCH}",
          "https://github.com/MubarizZaffar/VPR-Bench",
          "download the Nordland folder of https://surfdrive.surf.nl/files/index.php/s/sbZRXzYe3l0v67W, put its ref/ "
          f"and query/ in the dataset folder with {VPR_BENCH_RAW}/datasets/Nordland/ground_truth_new.npy (SHA-256 "
          "effb290a44fb4b8f11922303a37831a839f3b59e1ad8c5265e80024791db0a1a)"),
)
CATALOGUE: dict[str, Entry] = {e.name: e for e in ENTRIES}
#: Names the registry already knows (their own presets, :mod:`vprbench.datasets.paper_presets`).
BUILT_IN_PRESETS = ("nordland",)


def entry(name: str) -> Entry:
    """The catalogue entry ``name``.

    Raises:
        DatasetError: no such entry (the message lists them).
    """
    from vprbench.errors import DatasetError

    if name not in CATALOGUE:
        raise DatasetError(f"no dataset {name!r} in the download catalogue; known: {', '.join(CATALOGUE)} "
                           "(`vprbench datasets list`)")
    return CATALOGUE[name]


def dataset_kinds() -> dict[str, Any]:
    """Every entry as a named dataset kind for :mod:`vprbench.plugins.dataset_registry` (but those with a
    preset of their own): opened from its folder under the data root by :mod:`.catalogue_kinds`."""
    from vprbench.plugins.dataset_registry import DatasetKind

    module = "vprbench.datasets.downloads.catalogue_kinds"
    out = {}
    for e in ENTRIES:
        if e.name in BUILT_IN_PRESETS:
            continue
        how = "vprbench datasets download " + e.name if e.downloadable else "by hand: vprbench datasets download " + e.name
        out[e.name] = DatasetKind(e.name, f"{module}:open_preset", f"{module}:{PRESET_CONFIGS[e.kind]}",
                                  f"{e.title} ({how})", f"<data root>/{e.name}/ as {e.kind}")
    return out


#: The config class of the named presets of each layout kind (:mod:`.catalogue_kinds`).
PRESET_CONFIGS = {"vpr-tutorial": "TutorialPresetConfig", "vpr-bench": "VprBenchPresetConfig",
                  "vpr-datasets-downloader": "UtmPresetConfig"}
