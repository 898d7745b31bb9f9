/* ck_tables.c: the volume table (membrane model, ref.membrane.volume_coordinate_mL) and the CRC-8 table.
 * GENERATED — do not edit. Source: ref/datapath_constants.py and golden/protocol.py,
 * rendered by golden/header.py (python -m golden.header).
 * generator sha256: 0fe92c4347a6702b4f70b7839314a585cedebf5780773c3818f836681998c833
 */

#include "ck_params.h"

/* entry j: deflection code j << CK_VOL_TABLE_SHIFT (bin middle, w mm); Q9.6 mL;
 * beside each: real mL from the membrane model, represented mL, rounding error mL. */
const int16_t CK_FLASH ck_vol_table[CK_VOL_TABLE_LEN] = {
        13, /* [ 0] code    0, w  -50.750 mm: real    0.2078 mL, represented    0.2031 mL, error -0.0047 mL */
       437, /* [ 1] code   16, w  -49.163 mm: real    6.8327 mL, represented    6.8281 mL, error -0.0046 mL */
       858, /* [ 2] code   32, w  -47.575 mm: real   13.4097 mL, represented   13.4062 mL, error -0.0035 mL */
      1276, /* [ 3] code   48, w  -45.988 mm: real   19.9418 mL, represented   19.9375 mL, error -0.0043 mL */
      1692, /* [ 4] code   64, w  -44.400 mm: real   26.4320 mL, represented   26.4375 mL, error +0.0055 mL */
      2105, /* [ 5] code   80, w  -42.813 mm: real   32.8830 mL, represented   32.8906 mL, error +0.0076 mL */
      2515, /* [ 6] code   96, w  -41.225 mm: real   39.2975 mL, represented   39.2969 mL, error -0.0006 mL */
      2923, /* [ 7] code  112, w  -39.638 mm: real   45.6779 mL, represented   45.6719 mL, error -0.0060 mL */
      3330, /* [ 8] code  128, w  -38.050 mm: real   52.0267 mL, represented   52.0312 mL, error +0.0046 mL */
      3734, /* [ 9] code  144, w  -36.463 mm: real   58.3460 mL, represented   58.3438 mL, error -0.0022 mL */
      4137, /* [10] code  160, w  -34.875 mm: real   64.6380 mL, represented   64.6406 mL, error +0.0026 mL */
      4538, /* [11] code  176, w  -33.288 mm: real   70.9048 mL, represented   70.9062 mL, error +0.0015 mL */
      4937, /* [12] code  192, w  -31.700 mm: real   77.1481 mL, represented   77.1406 mL, error -0.0075 mL */
      5336, /* [13] code  208, w  -30.113 mm: real   83.3698 mL, represented   83.3750 mL, error +0.0052 mL */
      5733, /* [14] code  224, w  -28.525 mm: real   89.5717 mL, represented   89.5781 mL, error +0.0065 mL */
      6128, /* [15] code  240, w  -26.938 mm: real   95.7552 mL, represented   95.7500 mL, error -0.0052 mL */
      6523, /* [16] code  256, w  -25.350 mm: real  101.9219 mL, represented  101.9219 mL, error -0.0001 mL */
      6917, /* [17] code  272, w  -23.763 mm: real  108.0733 mL, represented  108.0781 mL, error +0.0048 mL */
      7309, /* [18] code  288, w  -22.175 mm: real  114.2107 mL, represented  114.2031 mL, error -0.0076 mL */
      7701, /* [19] code  304, w  -20.588 mm: real  120.3353 mL, represented  120.3281 mL, error -0.0072 mL */
      8093, /* [20] code  320, w  -19.000 mm: real  126.4484 mL, represented  126.4531 mL, error +0.0047 mL */
      8483, /* [21] code  336, w  -17.413 mm: real  132.5511 mL, represented  132.5469 mL, error -0.0042 mL */
      8873, /* [22] code  352, w  -15.825 mm: real  138.6444 mL, represented  138.6406 mL, error -0.0038 mL */
      9263, /* [23] code  368, w  -14.238 mm: real  144.7295 mL, represented  144.7344 mL, error +0.0049 mL */
      9652, /* [24] code  384, w  -12.650 mm: real  150.8072 mL, represented  150.8125 mL, error +0.0053 mL */
     10040, /* [25] code  400, w  -11.063 mm: real  156.8786 mL, represented  156.8750 mL, error -0.0036 mL */
     10428, /* [26] code  416, w   -9.475 mm: real  162.9444 mL, represented  162.9375 mL, error -0.0069 mL */
     10816, /* [27] code  432, w   -7.888 mm: real  169.0056 mL, represented  169.0000 mL, error -0.0056 mL */
     11204, /* [28] code  448, w   -6.300 mm: real  175.0629 mL, represented  175.0625 mL, error -0.0004 mL */
     11592, /* [29] code  464, w   -4.713 mm: real  181.1172 mL, represented  181.1250 mL, error +0.0078 mL */
     11979, /* [30] code  480, w   -3.125 mm: real  187.1693 mL, represented  187.1719 mL, error +0.0026 mL */
     12366, /* [31] code  496, w   -1.538 mm: real  193.2199 mL, represented  193.2188 mL, error -0.0011 mL */
     12753, /* [32] code  512, w   +0.050 mm: real  199.2697 mL, represented  199.2656 mL, error -0.0041 mL */
     13140, /* [33] code  528, w   +1.637 mm: real  205.3196 mL, represented  205.3125 mL, error -0.0071 mL */
     13528, /* [34] code  544, w   +3.225 mm: real  211.3703 mL, represented  211.3750 mL, error +0.0047 mL */
     13915, /* [35] code  560, w   +4.812 mm: real  217.4225 mL, represented  217.4219 mL, error -0.0006 mL */
     14303, /* [36] code  576, w   +6.400 mm: real  223.4769 mL, represented  223.4844 mL, error +0.0074 mL */
     14690, /* [37] code  592, w   +7.987 mm: real  229.5345 mL, represented  229.5312 mL, error -0.0033 mL */
     15078, /* [38] code  608, w   +9.575 mm: real  235.5959 mL, represented  235.5938 mL, error -0.0022 mL */
     15466, /* [39] code  624, w  +11.162 mm: real  241.6621 mL, represented  241.6562 mL, error -0.0058 mL */
     15855, /* [40] code  640, w  +12.750 mm: real  247.7338 mL, represented  247.7344 mL, error +0.0006 mL */
     16244, /* [41] code  656, w  +14.337 mm: real  253.8120 mL, represented  253.8125 mL, error +0.0005 mL */
     16633, /* [42] code  672, w  +15.925 mm: real  259.8975 mL, represented  259.8906 mL, error -0.0069 mL */
     17023, /* [43] code  688, w  +17.512 mm: real  265.9914 mL, represented  265.9844 mL, error -0.0070 mL */
     17414, /* [44] code  704, w  +19.100 mm: real  272.0947 mL, represented  272.0938 mL, error -0.0010 mL */
     17805, /* [45] code  720, w  +20.687 mm: real  278.2085 mL, represented  278.2031 mL, error -0.0054 mL */
     18197, /* [46] code  736, w  +22.275 mm: real  284.3339 mL, represented  284.3281 mL, error -0.0058 mL */
     18590, /* [47] code  752, w  +23.862 mm: real  290.4721 mL, represented  290.4688 mL, error -0.0033 mL */
     18984, /* [48] code  768, w  +25.450 mm: real  296.6244 mL, represented  296.6250 mL, error +0.0006 mL */
     19379, /* [49] code  784, w  +27.037 mm: real  302.7921 mL, represented  302.7969 mL, error +0.0047 mL */
     19775, /* [50] code  800, w  +28.625 mm: real  308.9768 mL, represented  308.9844 mL, error +0.0076 mL */
     20172, /* [51] code  816, w  +30.212 mm: real  315.1798 mL, represented  315.1875 mL, error +0.0077 mL */
     20570, /* [52] code  832, w  +31.800 mm: real  321.4028 mL, represented  321.4062 mL, error +0.0034 mL */
     20969, /* [53] code  848, w  +33.387 mm: real  327.6476 mL, represented  327.6406 mL, error -0.0070 mL */
     21371, /* [54] code  864, w  +34.975 mm: real  333.9158 mL, represented  333.9219 mL, error +0.0060 mL */
     21773, /* [55] code  880, w  +36.562 mm: real  340.2095 mL, represented  340.2031 mL, error -0.0064 mL */
     22178, /* [56] code  896, w  +38.150 mm: real  346.5306 mL, represented  346.5312 mL, error +0.0006 mL */
     22584, /* [57] code  912, w  +39.737 mm: real  352.8813 mL, represented  352.8750 mL, error -0.0063 mL */
     22993, /* [58] code  928, w  +41.325 mm: real  359.2638 mL, represented  359.2656 mL, error +0.0019 mL */
     23404, /* [59] code  944, w  +42.912 mm: real  365.6804 mL, represented  365.6875 mL, error +0.0071 mL */
     23817, /* [60] code  960, w  +44.500 mm: real  372.1338 mL, represented  372.1406 mL, error +0.0068 mL */
     24232, /* [61] code  976, w  +46.087 mm: real  378.6265 mL, represented  378.6250 mL, error -0.0015 mL */
     24650, /* [62] code  992, w  +47.675 mm: real  385.1614 mL, represented  385.1562 mL, error -0.0051 mL */
     25071, /* [63] code 1008, w  +49.262 mm: real  391.7413 mL, represented  391.7344 mL, error -0.0069 mL */
     25496 /* [64] code 1024, w  +50.850 mm: real  398.3693 mL, represented  398.3750 mL, error +0.0057 mL */
};

/* CRC-8/SMBUS (poly 0x07, MSB first) of each byte value: crc = table[crc ^ byte]. */
const uint8_t CK_FLASH ck_crc8_table[256] = {
    0x00u, 0x07u, 0x0eu, 0x09u, 0x1cu, 0x1bu, 0x12u, 0x15u, 0x38u, 0x3fu, 0x36u, 0x31u, 0x24u, 0x23u, 0x2au, 0x2du,
    0x70u, 0x77u, 0x7eu, 0x79u, 0x6cu, 0x6bu, 0x62u, 0x65u, 0x48u, 0x4fu, 0x46u, 0x41u, 0x54u, 0x53u, 0x5au, 0x5du,
    0xe0u, 0xe7u, 0xeeu, 0xe9u, 0xfcu, 0xfbu, 0xf2u, 0xf5u, 0xd8u, 0xdfu, 0xd6u, 0xd1u, 0xc4u, 0xc3u, 0xcau, 0xcdu,
    0x90u, 0x97u, 0x9eu, 0x99u, 0x8cu, 0x8bu, 0x82u, 0x85u, 0xa8u, 0xafu, 0xa6u, 0xa1u, 0xb4u, 0xb3u, 0xbau, 0xbdu,
    0xc7u, 0xc0u, 0xc9u, 0xceu, 0xdbu, 0xdcu, 0xd5u, 0xd2u, 0xffu, 0xf8u, 0xf1u, 0xf6u, 0xe3u, 0xe4u, 0xedu, 0xeau,
    0xb7u, 0xb0u, 0xb9u, 0xbeu, 0xabu, 0xacu, 0xa5u, 0xa2u, 0x8fu, 0x88u, 0x81u, 0x86u, 0x93u, 0x94u, 0x9du, 0x9au,
    0x27u, 0x20u, 0x29u, 0x2eu, 0x3bu, 0x3cu, 0x35u, 0x32u, 0x1fu, 0x18u, 0x11u, 0x16u, 0x03u, 0x04u, 0x0du, 0x0au,
    0x57u, 0x50u, 0x59u, 0x5eu, 0x4bu, 0x4cu, 0x45u, 0x42u, 0x6fu, 0x68u, 0x61u, 0x66u, 0x73u, 0x74u, 0x7du, 0x7au,
    0x89u, 0x8eu, 0x87u, 0x80u, 0x95u, 0x92u, 0x9bu, 0x9cu, 0xb1u, 0xb6u, 0xbfu, 0xb8u, 0xadu, 0xaau, 0xa3u, 0xa4u,
    0xf9u, 0xfeu, 0xf7u, 0xf0u, 0xe5u, 0xe2u, 0xebu, 0xecu, 0xc1u, 0xc6u, 0xcfu, 0xc8u, 0xddu, 0xdau, 0xd3u, 0xd4u,
    0x69u, 0x6eu, 0x67u, 0x60u, 0x75u, 0x72u, 0x7bu, 0x7cu, 0x51u, 0x56u, 0x5fu, 0x58u, 0x4du, 0x4au, 0x43u, 0x44u,
    0x19u, 0x1eu, 0x17u, 0x10u, 0x05u, 0x02u, 0x0bu, 0x0cu, 0x21u, 0x26u, 0x2fu, 0x28u, 0x3du, 0x3au, 0x33u, 0x34u,
    0x4eu, 0x49u, 0x40u, 0x47u, 0x52u, 0x55u, 0x5cu, 0x5bu, 0x76u, 0x71u, 0x78u, 0x7fu, 0x6au, 0x6du, 0x64u, 0x63u,
    0x3eu, 0x39u, 0x30u, 0x37u, 0x22u, 0x25u, 0x2cu, 0x2bu, 0x06u, 0x01u, 0x08u, 0x0fu, 0x1au, 0x1du, 0x14u, 0x13u,
    0xaeu, 0xa9u, 0xa0u, 0xa7u, 0xb2u, 0xb5u, 0xbcu, 0xbbu, 0x96u, 0x91u, 0x98u, 0x9fu, 0x8au, 0x8du, 0x84u, 0x83u,
    0xdeu, 0xd9u, 0xd0u, 0xd7u, 0xc2u, 0xc5u, 0xccu, 0xcbu, 0xe6u, 0xe1u, 0xe8u, 0xefu, 0xfau, 0xfdu, 0xf4u, 0xf3u
};
