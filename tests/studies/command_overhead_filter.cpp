// The compiled side of tests/studies/command_overhead.py: a "filter" taking FILTER_S seconds,
// reading the time stamps of the course npz it is given ({input}: stored members, as the harness
// writes them) and writing the text estimate form with printf (docs/estimate-format.md).
//   g++ -O2 -o filter command_overhead_filter.cpp && ./filter INPUT.npz OUTPUT.txt SECONDS
#include <chrono>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <string>
#include <thread>
#include <vector>

static uint64_t le(const unsigned char *p, int n) {
  uint64_t v = 0;
  for (int i = n - 1; i >= 0; --i) v = (v << 8) | p[i];
  return v;
}

// The data of the stored member `name` (its .npy bytes), from the zip's local headers.
static std::string member(const std::string &zip, const std::string &name) {
  size_t at = 0;
  while (at + 30 <= zip.size() && le((const unsigned char *)&zip[at], 4) == 0x04034b50) {
    const unsigned char *h = (const unsigned char *)&zip[at];
    uint64_t size = le(h + 22, 4);
    size_t n = le(h + 26, 2), x = le(h + 28, 2);
    std::string here = zip.substr(at + 30, n);
    for (size_t e = at + 30 + n; e + 4 <= at + 30 + n + x;) {  // zip64 extra: the real sizes
      const unsigned char *f = (const unsigned char *)&zip[e];
      if (le(f, 2) == 1 && size == 0xffffffffu) size = le(f + 4, 8);
      e += 4 + le(f + 2, 2);
    }
    if (le(h + 8, 2) != 0) { std::fprintf(stderr, "filter: %s is compressed\n", here.c_str()); std::exit(2); }
    if (here == name) return zip.substr(at + 30 + n + x, size);
    at += 30 + n + x + size;
  }
  std::fprintf(stderr, "filter: no %s in the input\n", name.c_str());
  std::exit(2);
}

int main(int argc, char **argv) {
  if (argc != 4) { std::fprintf(stderr, "usage: filter INPUT.npz OUTPUT.txt SECONDS\n"); return 2; }
  auto t0 = std::chrono::steady_clock::now();  // reading the input is the filter's work too
  std::ifstream in(argv[1], std::ios::binary | std::ios::ate);
  std::string zip(static_cast<size_t>(in.tellg()), '\0');
  in.seekg(0);
  in.read(&zip[0], static_cast<std::streamsize>(zip.size()));
  std::string npy = member(zip, "time_stamps.npy");  // (1, N) float64, little-endian
  size_t header = npy[6] == 1 ? 10 + le((const unsigned char *)&npy[8], 2) : 12 + le((const unsigned char *)&npy[8], 4);
  size_t N = (npy.size() - header) / 8;
  std::vector<double> t(N);
  std::memcpy(t.data(), npy.data() + header, 8 * N);
  std::this_thread::sleep_until(t0 + std::chrono::duration<double>(std::atof(argv[3])));
  FILE *out = std::fopen(argv[2], "w");
  std::fprintf(out, "# covariance_convention: right\n");
  for (size_t k = 0; k < N; ++k) {  // identity poses, a growing covariance
    double P[6][6] = {};
    for (int i = 0; i < 6; ++i) P[i][i] = 1e-3 * (k + 1);
    std::fprintf(out, "%.9f %.9f %.9f %.9f %.9f %.9f %.9f %.9f", t[k], 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0);
    for (int i = 0; i < 6; ++i) for (int j = i; j < 6; ++j) std::fprintf(out, " %.17g", P[i][j]);
    std::fprintf(out, "\n");
  }
  return std::fclose(out) == 0 ? 0 : 1;
}
