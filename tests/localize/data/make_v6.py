"""How gp-v6*.npz/parquet were made: run from a checkout of fpkit 0870add (the last with model
format 6), ``python make_v6.py <that checkout> <this folder>``. The model is the
localizer of that version at its defaults (the GP and its 0.2 WKNN companion) on a 2 m grid;
the predictions are of the test set below, with and without the companion."""
import sys
from pathlib import Path

sys.path.insert(0, sys.argv[1])
from fpkit.localize import GPLocalizer
from tests.localize.synthetic import synthetic_floor

out = Path(sys.argv[2])
b, rss, fpset, train_xy = synthetic_floor()
model = GPLocalizer(grid_m=2.0).fit(fpset(train_xy, rss(train_xy), "t"), {"B": b})
test = fpset(train_xy[::5] + 1, rss(train_xy[::5] + 1, a=0.9, bb=-4), "q", device="other")
model.save(out / "gp-v6.npz")
model.predict(test).to_parquet(out / "gp-v6-predictions.parquet")
model.wknn_weight = 0.0
model.predict(test).to_parquet(out / "gp-v6-predictions-gp-alone.parquet")
