"""Writes engine_prius_jpn15_bsfc_gpkwh.csv from the fuel-use map of NREL ADVISOR's data file
FC_PRIUS_JPN.m (Toyota Prius 1.5 L Atkinson-cycle engine, 43 kW; fuel use from Feng An's model
(ANL) calibrated with dynamometer test data; marked non-proprietary in the file).

The source gives fuel use in g/s on a speed x torque grid (torque in lb ft) and the engine's
full-load torque per speed. Here each point on or under the full-load curve becomes BSFC in
g/kWh (g/s / kW x 3600). Points the source fills beyond the full-load curve (its fuel use is
flat there) take the BSFC of the last point under it at the same speed. So that the plant can
count the fuel of every operating point of the target engine (whose BMEP reaches further), the
grid is extended, each extension holding the nearest measured BSFC [A]: a 500 rpm column (the
1000 rpm values), 4500-6000 rpm columns (the 4000 rpm values) and rows up to 135 N m (the last
point under the full-load curve). Run: python3 plant/data/make_engine_prius_jpn15.py
"""

import math
import os

LBFT_TO_NM = 1.356  # as in the source file
SPEED_RPM = [1000, 1250, 1500, 1750, 2000, 2250, 2500, 2750, 3000, 3250, 3500, 4000]
TORQUE_LBFT = [6.3, 12.5, 18.8, 25.1, 31.3, 37.6, 43.9, 50.1, 56.4, 62.7, 68.9, 75.2]
FULL_LOAD_LBFT = [57, 60.5, 62.5, 64, 65.9, 67.2, 68.5, 69.8, 71.1, 72.4, 73.7, 75.2]
# fc_fuel_map, g/s: one row per speed, one column per torque
FUEL_G_S = """
0.1513 0.1984 0.2455 0.2925 0.3396 0.3867 0.4338 0.4808 0.5279 0.5279 0.5279 0.5279
0.1834 0.2423 0.3011 0.3599 0.4188 0.4776 0.5365 0.5953 0.6541 0.6689 0.6689 0.6689
0.2145 0.2851 0.3557 0.4263 0.4969 0.5675 0.6381 0.7087 0.7793 0.8146 0.8146 0.8146
0.2451 0.3274 0.4098 0.4922 0.5746 0.6570 0.7393 0.8217 0.9041 0.9659 0.9659 0.9659
0.2759 0.3700 0.4642 0.5583 0.6525 0.7466 0.8408 0.9349 1.0291 1.1232 1.1232 1.1232
0.3076 0.4135 0.5194 0.6253 0.7312 0.8371 0.9430 1.0490 1.1549 1.2608 1.2873 1.2873
0.3407 0.4584 0.5761 0.6937 0.8114 0.9291 1.0468 1.1645 1.2822 1.3998 1.4587 1.4587
0.3773 0.5068 0.6362 0.7657 0.8951 1.0246 1.1540 1.2835 1.4129 1.5424 1.6395 1.6395
0.4200 0.5612 0.7024 0.8436 0.9849 1.1261 1.2673 1.4085 1.5497 1.6910 1.8322 1.8322
0.4701 0.6231 0.7761 0.9290 1.0820 1.2350 1.3880 1.5410 1.6940 1.8470 1.9999 2.0382
0.5290 0.6938 0.8585 1.0233 1.1880 1.3528 1.5175 1.6823 1.8470 2.0118 2.1766 2.2589
0.6789 0.8672 1.0555 1.2438 1.4321 1.6204 1.8087 1.9970 2.1852 2.3735 2.5618 2.7501
"""
EXTRA_LOW_SPEED_RPM = [500]
EXTRA_HIGH_SPEED_RPM = [4500, 5000, 5500, 6000]
EXTRA_TORQUE_NM = [110.0, 120.0, 135.0]
# A point counts as measured while it lies on or under the full-load curve and its fuel use
# still rises with torque at the rate of the points before it (the source's fuel use is linear
# in torque, then flat past the full-load curve).
RATE_SHARE = 0.9


def bsfc_by_speed():
    fuel = [[float(x) for x in line.split()] for line in FUEL_G_S.strip().splitlines()]
    torque = [t * LBFT_TO_NM for t in TORQUE_LBFT]
    out = []
    for i, n in enumerate(SPEED_RPM):
        w = n * 2.0 * math.pi / 60.0
        row, last, measured = [], None, True
        for j, t in enumerate(torque):
            f = fuel[i][j]
            rising = j < 2 or f - fuel[i][j - 1] >= RATE_SHARE * (fuel[i][j - 1] - fuel[i][j - 2])
            measured = measured and rising and t <= FULL_LOAD_LBFT[i] * LBFT_TO_NM + 0.05
            if measured:
                last = f / (t * w / 1000.0) * 3600.0
            row.append(last)
        out.append(row)
    return torque, out


def main():
    torque, bsfc = bsfc_by_speed()
    cols = EXTRA_LOW_SPEED_RPM + SPEED_RPM + EXTRA_HIGH_SPEED_RPM
    rows = torque + EXTRA_TORQUE_NM
    here = os.path.dirname(os.path.abspath(__file__))
    with open(os.path.join(here, "engine_prius_jpn15_bsfc_gpkwh.csv"), "w") as f:
        f.write(
            "# ADVISOR FC_PRIUS_JPN.m: Prius_jpn 1.5 L Atkinson 43 kW (Feng An's model, ANL, "
            "calibrated with test data). BSFC g/kWh = fuel g/s / kW x 3600\n"
            "# rows: torque_Nm, cols: speed_rpm; written by make_engine_prius_jpn15.py. Held "
            "[A]: columns 500 and 4500-6000 rpm, rows 110-135 N m, points past the full-load "
            "curve\n"
        )
        f.write("torque_Nm\\speed_rpm," + ",".join(str(c) for c in cols) + "\n")
        for r, t in enumerate(rows):
            j = min(r, len(torque) - 1)
            vals = []
            for c in cols:
                i = SPEED_RPM.index(c) if c in SPEED_RPM else (0 if c < SPEED_RPM[0] else -1)
                vals.append("%.1f" % bsfc[i][j])
            f.write("%.2f," % t + ",".join(vals) + "\n")


if __name__ == "__main__":
    main()
