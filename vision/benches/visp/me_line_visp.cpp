// Times ViSP 3.5 vpMeLine on line/ as vservo's me_lines bench times MeLineTracker: init on
// frame 1, track frames 2..33, the whole run divided by 32. Prints median and fastest of `runs`.
// Not part of the build (ViSP is not a dependency): the anchor of benches/me_lines.rs, run next
// to `examples/me_line_profile.rs visp` for a comparison under the same load.
//
//   apt-get install libvisp-me-dev libvisp-io-dev   # Debian 12: ViSP 3.5.0
//   g++ -O2 -I/usr/include/x86_64-linux-gnu -I/usr/include/opencv4 me_line_visp.cpp \
//       -o me_line_visp -lvisp_me -lvisp_io -lvisp_core
//   ./me_line_visp 201
#include <visp3/core/vpImage.h>
#include <visp3/io/vpImageIo.h>
#include <visp3/me/vpMe.h>
#include <visp3/me/vpMeLine.h>
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <vector>

int main(int argc, char **argv) {
  int runs = argc > 1 ? atoi(argv[1]) : 41;
  std::vector<vpImage<unsigned char>> frames(33);
  for (int k = 0; k < 33; k++) {
    char p[256];
    snprintf(p, sizeof p, "/usr/share/visp-images-data/ViSP-images/line/image.%04d.pgm", k + 1);
    vpImageIo::read(frames[k], p);
  }
  std::vector<double> t;
  int lost = 0;
  for (int r = 0; r < runs; r++) {
    auto t0 = std::chrono::steady_clock::now();
    vpMe me;
    me.setRange(15);
    me.setPointsToTrack(160);
    me.setThreshold(15000);
    vpMeLine line;
    line.setMe(&me);
    line.setDisplay(vpMeSite::NONE);
    vpImagePoint a, b;
    a.set_i(96); a.set_j(191);
    b.set_i(122); b.set_j(211);
    line.initTracking(frames[0], a, b);
    for (int k = 1; k < 33; k++) {
      try { line.track(frames[k]); } catch (...) { lost++; }
    }
    auto t1 = std::chrono::steady_clock::now();
    t.push_back(std::chrono::duration<double>(t1 - t0).count() / 32.0);
    if (r == 0) printf("rho %.6f theta %.6f sites %u\n", line.getRho(), line.getTheta(), line.getNbPoints());
  }
  std::sort(t.begin(), t.end());
  printf("vpMeLine line/: median %.1f us/frame, fastest %.1f us/frame over %d runs (lost %d)\n",
         t[t.size() / 2] * 1e6, t[0] * 1e6, runs, lost);
  return 0;
}
